"""Stage 5, normalisers: straight line, geodesic (fast marching), the CNN.
"""
