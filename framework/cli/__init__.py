"""The command-line tools: ``bayesmotion`` (runs, sweeps, ``plugins``, ``collect``),
``bayesmotion-data``, and what they print when something goes wrong.
"""
