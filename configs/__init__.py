"""The Hydra configs of bayesmotion, installed as the package ``bayesmotion.configs``."""
