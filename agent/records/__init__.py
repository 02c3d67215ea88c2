"""The agent's per-tick data contract (tick.py) and its JSON codec (codec.py)."""
