"""Support for tests, benchmarks and the demo: nodes as processes, costmap and TF stand-ins.

Not part of what a robot runs; nothing in core/ or nodes/ imports it.
"""
