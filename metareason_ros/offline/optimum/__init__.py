"""Stage 3, the reference optimum of a problem: lattice search on the C-space map, shortened and
verified.
"""
