"""One run from config to results: the runner and its fold step, the video an image observation
sees, evaluation (metrics, posterior analysis), sweeps and the run's log.
"""
