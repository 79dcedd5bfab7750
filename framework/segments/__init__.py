"""Motion cut into segments (the prior's unit), the train/test folds, and whole sequences
blended back from segment estimates.
"""
