"""Training: profile sets from datasets, the stopping policies and the CNN normaliser."""
