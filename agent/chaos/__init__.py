"""Fault injection for the full-stack chaos runner (`ddsmc chaos`): a lossy/delaying bus wrapper
(loaded by the agent only when DDSMC_CHAOS_FILE is set), the fault catalogue and the runner."""
