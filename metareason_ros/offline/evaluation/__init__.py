"""Stage 7, training and evaluation: every method's training, the paper's protocol and tables, the
paper's published numbers.
"""
