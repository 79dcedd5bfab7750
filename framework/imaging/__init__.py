"""Cameras and image sequences: the orthographic image camera, and reading and writing video
files, GIFs and image folders.
"""
