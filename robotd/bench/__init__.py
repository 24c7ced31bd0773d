"""The performance suite (`robotd bench`): per-area stage modules built on core.py."""
