"""The experiment's config: its structured schema, and the checks every key and number passes
before any work.
"""
