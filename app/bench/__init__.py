"""Benchmarks behind `twinscope bench NAME`: each module's `run()` returns its figures; nothing outside this package imports them."""
