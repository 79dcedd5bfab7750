"""The studio: the paper's interactive correction tool, in the browser.

``bayesmotion studio [PATH]`` opens a video (a file or a folder of images), a finished video
run's directory, or the synthetic walk, estimates its 3-D motion, and serves a page where
the user drags the figure's markers on any frame to place springs; the touched segments are
solved again (:class:`bayesmotion.pipeline.session.Session`) and the page redraws.

The rooms: :mod:`~bayesmotion.studio.loading` builds what a session needs from the same
Hydra configs the runs use; :mod:`~bayesmotion.studio.model` holds the session's state
(springs, undo and redo, the tracked range, the person tracked) with no user interface, so
that everything the page does is tested without a browser;
:mod:`~bayesmotion.studio.workspace` holds the session served and opens another in its place;
:mod:`~bayesmotion.studio.exports`
writes the result; :mod:`~bayesmotion.studio.access` decides who may load what;
:mod:`~bayesmotion.studio.page` draws the page (NiceGUI) and :mod:`~bayesmotion.studio.server`
serves it.
"""
