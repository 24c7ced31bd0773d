"""Match logs in MCAP: :mod:`robotd.matchlog.writer` (a folder of rotated, capped files,
written off the caller's thread) and :mod:`robotd.matchlog.reader` (finished or cut-off
files, read back)."""
