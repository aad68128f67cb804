"""Stage 4, data: workspace distributions, datasets (generation on a pool or Ray, Parquet, resume,
events), relabelling and re-running datasets in place.
"""
