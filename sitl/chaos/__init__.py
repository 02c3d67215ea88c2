"""`ddsmc chaos`: the fault catalogue (catalogue.py), each fault a full-stack flight judged from the
vehicles' truth (runner.py). The agents' own seam for injected Zenoh loss and delay is
agent/io/chaos_bus.py."""
