"""Core: environment maps, lights, HDR file I/O, tone mapping, errors; everything else builds on these."""
