"""Stage 1, the world: workspaces (grids, map_server maps), robots (footprints) and collision
checking (exact check, C-space map, compiled kernels).
"""
