"""The studio's page (NiceGUI): the video with the figure over it, the timeline, the 3-D view.

Why NiceGUI: its ``interactive_image`` is an image with an SVG overlay that reports mouse
events in the image's own pixel coordinates, which is exactly a draggable figure on a video
frame, and its ``scene`` is three.js with orbit controls, for the 3-D figure; the page is
written in Python beside the model it drives, and Vue, Quasar and three.js ship inside
NiceGUI's wheel, so the page loads with no network. (Dash would draw the overlay as Plotly
shapes, whose drag edits arrive only as whole-figure relayouts; Panel's Bokeh canvas has no
three.js view.)

One :class:`StudioPage` per open tab. The first tab edits; any other is read-only until the
editor closes (two tabs editing one session would undo each other's springs), and every tab
redraws when the session's revision changes, so a read-only tab follows the edits. Every
change goes through :class:`~bayesmotion.studio.model.StudioModel`, whose refusals
(:class:`~bayesmotion.studio.model.StudioError`) are shown as messages in the page.

The elements the browser tests read carry ``data-testid`` attributes; the figure's circles
carry ``data-role`` (``estimate``, ``truth``, ``spring``), ``data-marker`` and their image
coordinates ``data-u``, ``data-v``.
"""

from __future__ import annotations

import html
import logging
from dataclasses import dataclass
from typing import Callable

import numpy as np

from bayesmotion.studio import exports
from bayesmotion.studio.access import SessionFiles
from bayesmotion.studio.model import Redraw, StudioError, StudioModel
from bayesmotion.studio.workspace import Workspace

log = logging.getLogger(__name__)

#: How far (in displayed pixels) from a marker a press still picks it up.
PICK_RADIUS_PX = 14.0
#: The video is shown this wide in the page (pixels on screen).
DISPLAY_WIDTH = 640
#: The 3-D view redraws this often (three.js renders continuously; in software, as in a
#: headless browser, every frame costs the CPU the solver needs).
SCENE_FPS = 10
ESTIMATE = "#ff7f0e"
TRUTH = "#2ca02c"
SPRING = "#1f77b4"


@dataclass
class Editing:
    """Which tab may edit (the first one open), shared by every tab of a server;
    ``connected(tab)`` says whether a tab is still open (a reloaded tab is a new one, and
    its old self may not have said goodbye yet)."""

    connected: Callable[[str], bool] = lambda tab: True
    editor: str | None = None

    def claim(self, tab: str) -> bool:
        if self.editor is None or (self.editor != tab and not self.connected(self.editor)):
            self.editor = tab
        return self.editor == tab

    def release(self, tab: str) -> None:
        if self.editor == tab:
            self.editor = None


def stick_transform(a: np.ndarray, b: np.ndarray) -> tuple[list[list[float]], float]:
    """The rotation taking the x axis to the direction from ``a`` to ``b``, and the
    length: a unit line along x, scaled by the length, rotated and moved to ``a``, is the
    stick (three.js applies scale, then rotation, then position)."""
    direction = np.asarray(b, float) - np.asarray(a, float)
    length = float(np.linalg.norm(direction))
    if not np.isfinite(length) or length < 1e-9:
        return np.eye(3).tolist(), 1e-6
    x = direction / length
    helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(helper, x)
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    return np.column_stack([x, y, z]).tolist(), length


def overlay_svg(model: StudioModel, frame: int, drag: tuple[str, float, float] | None,
                selected: str | None) -> str:
    """The SVG drawn over frame ``frame``: the truth as a faint ghost (where known), the
    estimate's sticks and markers, the springs, and the marker being dragged."""
    width, _ = model.image_size
    radius = max(width / 110.0, 0.8)
    stroke = radius * 0.5
    names = model.marker_names
    parts = [f'<rect data-role="frame" data-frame="{frame}" width="0" height="0"/>']

    def sticks(pixels: np.ndarray, colour: str, opacity: float, role: str) -> None:
        for a, b in model.sticks:
            if np.all(np.isfinite(pixels[[a, b]])):
                parts.append(f'<line data-role="{role}-stick" x1="{pixels[a, 0]:.2f}" '
                             f'y1="{pixels[a, 1]:.2f}" x2="{pixels[b, 0]:.2f}" '
                             f'y2="{pixels[b, 1]:.2f}" stroke="{colour}" '
                             f'stroke-opacity="{opacity}" stroke-width="{stroke:.2f}"/>')

    def circles(pixels: np.ndarray, colour: str, opacity: float, role: str,
                scale: float = 1.0) -> None:
        for m, name in enumerate(names):
            if np.all(np.isfinite(pixels[m])):
                parts.append(f'<circle data-role="{role}" data-marker="{html.escape(name)}" '
                             f'data-u="{pixels[m, 0]:.3f}" data-v="{pixels[m, 1]:.3f}" '
                             f'cx="{pixels[m, 0]:.2f}" cy="{pixels[m, 1]:.2f}" '
                             f'r="{radius * scale:.2f}" fill="{colour}" '
                             f'fill-opacity="{opacity}"/>')

    if model.has_truth:
        truth = model.pixels(model.clip.markers[frame])
        sticks(truth, TRUTH, 0.35, "truth")
        circles(truth, TRUTH, 0.35, "truth", 0.8)
    estimate = model.pixels(model.track()[frame])
    if drag is not None:
        m = names.index(drag[0])
        estimate = estimate.copy()
        estimate[m] = drag[1:]
    sticks(estimate, ESTIMATE, 0.9, "estimate")
    circles(estimate, ESTIMATE, 0.95, "estimate")
    for name, (u, v) in model.springs_on(frame).items():
        half = radius * 1.2
        parts.append(f'<rect data-role="spring" data-marker="{html.escape(name)}" '
                     f'data-u="{u:.3f}" data-v="{v:.3f}" x="{u - half:.2f}" '
                     f'y="{v - half:.2f}" width="{2 * half:.2f}" height="{2 * half:.2f}" '
                     f'fill="none" stroke="{SPRING}" stroke-width="{stroke:.2f}"/>')
    if selected is not None and selected in names and drag is None:
        m = names.index(selected)
        if np.all(np.isfinite(estimate[m])):
            parts.append(f'<circle data-role="selected" cx="{estimate[m, 0]:.2f}" '
                         f'cy="{estimate[m, 1]:.2f}" r="{radius * 1.8:.2f}" fill="none" '
                         f'stroke="#d62728" stroke-width="{stroke:.2f}"/>')
    return "".join(parts)


class StudioPage:
    """One tab's page over the shared model."""

    def __init__(self, workspace: Workspace, files: SessionFiles, editing: Editing,
                 tab: str, run_in_thread: Callable) -> None:
        self.workspace, self.generation = workspace, workspace.generation
        self.model: StudioModel = workspace.model
        self.files, self.editing, self.tab = files, editing, tab
        self.run_in_thread = run_in_thread
        self.frame = 0
        self.drag: tuple[str, float, float] | None = None
        self.selected: str | None = None
        self.picking_person = False
        self.playing = False
        self.shown_revision = -1
        self.busy = False

    # ------------------------------------------------------------------ building
    def build(self) -> None:
        from nicegui import ui

        model = self.model
        editor = self.editing.claim(self.tab)
        width, height = model.image_size
        ui.page_title(f"bayesmotion studio: {model.clip.name}")
        with ui.row().classes("items-center w-full gap-4"):
            ui.label(f"bayesmotion studio: {model.clip.name}").classes("text-h6")
            self.score_label = ui.label("").props('data-testid="score"').classes("text-bold")
            self.revision_label = ui.label("").props('data-testid="revision"') \
                .classes("text-grey-6")
            self.timing_label = ui.label("").props('data-testid="timing"') \
                .classes("text-grey-7")
        self.message = ui.label("" if editor else
                                "Another tab is editing this session: this one only "
                                "watches (close the other tab to edit here).") \
            .props('data-testid="message"').classes("text-negative")
        with ui.row().classes("w-full no-wrap items-start gap-6"):
            with ui.column().classes("gap-2"):
                self.image = ui.interactive_image(
                    "/studio/frame/0", content="",
                    events=["mousedown", "mousemove", "mouseup", "mouseleave"],
                    on_mouse=self.on_mouse,
                    # the overlay is made here from numbers and escaped marker names only,
                    # so the browser need not sanitise it again at every redraw
                    sanitize=False).props('data-testid="video"') \
                    .style(f"width: {DISPLAY_WIDTH}px; image-rendering: pixelated; "
                           f"cursor: crosshair")
                with ui.row().classes("items-center gap-2 w-full"):
                    self.play_button = ui.button("play", on_click=self.toggle_play) \
                        .props('data-testid="play" dense')
                    self.slider = ui.slider(min=0, max=model.n_frames - 1, value=0,
                                            on_change=lambda e: self.show_frame(e.value)) \
                        .props('data-testid="timeline" label').style("width: 380px")
                    self.frame_input = ui.number("frame", value=0, min=0,
                                                 max=model.n_frames - 1, step=1,
                                                 on_change=self.on_frame_input) \
                        .props('data-testid="frame" dense').style("width: 90px")
                with ui.row().classes("items-center gap-2"):
                    self.undo_button = ui.button("undo", on_click=self.undo) \
                        .props('data-testid="undo" dense')
                    self.redo_button = ui.button("redo", on_click=self.redo) \
                        .props('data-testid="redo" dense')
                    ui.button("delete spring", on_click=self.delete_selected) \
                        .props('data-testid="delete" dense')
                    ui.button("pick person", on_click=self.start_pick) \
                        .props('data-testid="pick" dense')
                with ui.row().classes("items-center gap-2"):
                    ui.label("tracked frames")
                    self.first_input = ui.number("first", value=model.range[0], min=0,
                                                 max=model.n_frames - 1, step=1) \
                        .props('data-testid="range-first" dense').style("width: 80px")
                    self.last_input = ui.number("last", value=model.range[1] - 1, min=0,
                                                max=model.n_frames - 1, step=1) \
                        .props('data-testid="range-last" dense').style("width: 80px")
                    ui.button("track range", on_click=self.apply_range) \
                        .props('data-testid="track-range" dense')
                with ui.row().classes("items-center gap-2"):
                    ui.label("export")
                    for extension in exports.formats():
                        ui.button(extension[1:].upper(),
                                  on_click=lambda _, e=extension: self.export(e)) \
                            .props(f'data-testid="export-{extension[1:]}" dense outline')
                    ui.button("springs CSV", on_click=self.download_springs) \
                        .props('data-testid="export-springs" dense outline')
                with ui.row().classes("items-center gap-2"):
                    self.open_input = ui.input("open another video, image folder or run "
                                               "directory").props(
                        'data-testid="open-path" dense').style("width: 420px")
                    ui.button("open", on_click=self.open_other) \
                        .props('data-testid="open" dense')
                self.replay_label = ui.label(self._replay_text()) \
                    .props('data-testid="replay"').classes("text-caption text-grey-8") \
                    .style(f"max-width: {DISPLAY_WIDTH}px")
            with ui.column():
                ui.label("3-D estimate (drag to orbit)" +
                         (", truth in faint green" if model.has_truth else ""))
                self.scene = ui.scene(width=480, height=420, grid=(6, 12), fps=SCENE_FPS) \
                    .props('data-testid="scene"')
                self._build_figure()
        ui.label("Drag a marker to where it belongs on this frame to place a spring; "
                 "shift-click a spring to delete it; ctrl+z / ctrl+y undo and redo. "
                 f"The video is {width} x {height} pixels.").classes("text-caption")
        ui.keyboard(on_key=self.on_key)
        ui.timer(0.2, self.follow)
        self.player = ui.timer(1.0 / max(model.clip.fps, 1.0), self.advance, active=False)
        ui.context.client.on_disconnect(lambda: self.editing.release(self.tab))
        self.redraw()

    def _build_figure(self) -> None:
        model = self.model
        track = model.track()
        finite = track[np.all(np.isfinite(track), axis=(1, 2))]
        self.origin = (np.mean(finite.reshape(-1, 3), axis=0) if len(finite)
                       else np.zeros(3))
        self.origin[2] = 0.0
        with self.scene:
            self.estimate_lines = [self.scene.line([0, 0, 0], [1, 0, 0]).material(ESTIMATE)
                                   for _ in model.sticks]
            self.truth_lines = ([self.scene.line([0, 0, 0], [1, 0, 0])
                                 .material(TRUTH, opacity=0.35) for _ in model.sticks]
                                if model.has_truth else [])
        self.scene.move_camera(x=1.0, y=-2.0, z=1.5, look_at_x=0.0, look_at_y=0.0,
                               look_at_z=0.9, duration=0.0)

    # ------------------------------------------------------------------ drawing
    def redraw(self) -> None:
        """Draw the current frame and the numbers (called after every change)."""
        model = self.model
        self.shown_revision = model.revision
        self.image.set_source(f"/studio/frame/{self.frame}")
        self.image.content = overlay_svg(model, self.frame, self.drag, self.selected)
        score, metric = model.last.score, model.source.metric
        self.score_label.text = ("no truth to score against" if score is None else
                                 f"{metric.label} {score:.1f} "
                                 f"{metric.shown_unit or metric.unit}".rstrip())
        self.revision_label.text = f"revision {model.revision}"
        last = model.last
        self.timing_label.text = (f"{last.segments} segment(s) solved in "
                                  f"{last.seconds:.3f} s")
        self.undo_button.set_enabled(model.can_undo)
        self.redo_button.set_enabled(model.can_redo)
        self.replay_label.text = self._replay_text()       # a picked person moves the camera
        self._draw_figure()

    def _replay_text(self) -> str:
        return (f"Springs are saved in {self.model.springs_path}; replay them as a batch run "
                f"with: {self.model.replay_command()}")

    def _draw_figure(self) -> None:
        model = self.model
        estimate = model.track()[self.frame] - self.origin
        for line, (a, b) in zip(self.estimate_lines, model.sticks):
            self._place_line(line, estimate[a], estimate[b])
        if self.truth_lines:
            truth = model.clip.markers[self.frame] - self.origin
            view = model.camera.view_direction
            seen = np.all(np.isfinite(estimate), axis=-1) & np.all(np.isfinite(truth), axis=-1)
            if seen.any():     # the depth no view sees, taken from the estimate
                truth = truth + float(((estimate - truth) @ view)[seen].mean()) * view
            for line, (a, b) in zip(self.truth_lines, model.sticks):
                self._place_line(line, truth[a], truth[b])

    @staticmethod
    def _place_line(line, a: np.ndarray, b: np.ndarray) -> None:
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            line.visible(False)
            return
        rotation, length = stick_transform(a, b)
        line.visible(True)
        line.move(*map(float, a)).rotate_R(rotation).scale(length, 1.0, 1.0)

    def say(self, text: str) -> None:
        self.message.text = text

    def follow(self) -> None:
        """Redraw when the session changed (in this tab or another); take over editing
        when the editing tab has gone (closed, or reloaded as this one); load the page
        again when another video is served."""
        from nicegui import ui

        if self.workspace.generation != self.generation:
            self.generation = self.workspace.generation
            ui.navigate.reload()
            return
        if self.message.text.startswith("Another tab") and self.editing.claim(self.tab):
            self.say("")
        if self.model.revision != self.shown_revision and not self.busy:
            self.redraw()

    # ------------------------------------------------------------------ time
    def show_frame(self, frame: float) -> None:
        frame = int(round(float(frame)))
        if not 0 <= frame < self.model.n_frames or frame == self.frame:
            return
        self.frame, self.drag = frame, None
        self.slider.value = frame
        self.frame_input.value = frame
        self.redraw()

    def on_frame_input(self, event) -> None:
        if event.value is None:
            return
        try:
            self.show_frame(float(event.value))
        except (TypeError, ValueError):
            self.say(f"frame must be a number, got {event.value!r}")

    def toggle_play(self) -> None:
        self.playing = not self.playing
        self.player.active = self.playing
        self.play_button.text = "pause" if self.playing else "play"

    def advance(self) -> None:
        start, stop = self.model.range
        following = self.frame + 1 if start <= self.frame + 1 < stop else start
        self.show_frame(following)

    # ------------------------------------------------------------------ editing
    def _may_edit(self) -> bool:
        if not self.editing.claim(self.tab):
            self.say("Another tab is editing this session: this one only watches.")
            return False
        return True

    async def _change(self, change: Callable[[], Redraw], long: bool = False) -> None:
        """Make a change and redraw. A spring's change re-solves one or two segments
        (about 0.1 s) and runs right here: in a thread beside the server's event loop the
        solver's many small numpy steps wait for the interpreter lock at every switch,
        which doubled its time. ``long`` changes (a new range or person: every segment)
        run in a thread, so the page stays alive meanwhile."""
        from nicegui import ui

        if self.busy:
            self.say("still solving the last change")
            return
        self.busy = True
        try:
            if long:
                self.say("solving every segment of the tracked range ...")
                await self.run_in_thread(change)
            else:
                change()
            self.say("")
        except StudioError as exc:
            self.say(str(exc))
            ui.notify(str(exc), type="warning")
        finally:
            self.busy = False
            self.drag = None
            self.redraw()

    def _nearest(self, u: float, v: float, role: str) -> str | None:
        model = self.model
        if role == "spring":
            points = model.springs_on(self.frame)
            names, pixels = list(points), np.array(list(points.values())).reshape(-1, 2)
        else:
            names = list(model.marker_names)
            pixels = model.pixels(model.track()[self.frame])
        if not len(names):
            return None
        distance = np.linalg.norm(pixels - [u, v], axis=-1)
        distance = np.where(np.isfinite(distance), distance, np.inf)
        best = int(np.argmin(distance))
        limit = PICK_RADIUS_PX * model.image_size[0] / DISPLAY_WIDTH
        return names[best] if distance[best] <= limit else None

    async def on_mouse(self, event) -> None:
        u, v = float(event.image_x), float(event.image_y)
        kind = event.type
        if kind == "mousedown":
            if not self._may_edit():
                return
            if self.picking_person:
                self.picking_person = False
                await self._change(lambda: self.model.pick_person(u, v), long=True)
                return
            if event.shift:
                name = self._nearest(u, v, "spring")
                if name is not None:
                    await self._change(lambda: self.model.remove(self.frame, name))
                return
            start, stop = self.model.range
            if not start <= self.frame < stop:
                self.say(f"Frame {self.frame} is outside the tracked range (frames {start} "
                         f"to {stop - 1}): widen the range to place springs here.")
                return
            name = self._nearest(u, v, "estimate")
            if name is not None:
                self.drag, self.selected = (name, u, v), name
                self.image.content = overlay_svg(self.model, self.frame, self.drag, None)
        elif kind == "mousemove" and self.drag is not None:
            self.drag = (self.drag[0], u, v)
            self.image.content = overlay_svg(self.model, self.frame, self.drag, None)
        elif kind == "mouseup" and self.drag is not None:
            name, frame = self.drag[0], self.frame
            await self._change(lambda: self.model.place(frame, name, u, v))
        elif kind == "mouseleave" and self.drag is not None:
            self.drag = None
            self.say("The drag left the image: no spring was placed.")
            self.redraw()

    async def undo(self) -> None:
        if self._may_edit():
            await self._change(self.model.undo)

    async def redo(self) -> None:
        if self._may_edit():
            await self._change(self.model.redo)

    async def delete_selected(self) -> None:
        if not self._may_edit():
            return
        if self.selected is None:
            self.say("select a marker first (press on it), then delete its spring")
            return
        name, frame = self.selected, self.frame
        await self._change(lambda: self.model.remove(frame, name))

    def start_pick(self) -> None:
        if self._may_edit():
            self.picking_person = True
            self.say(f"Click the person to track on frame {self.model.range[0]} (the tracked "
                     f"range's first frame).")
            self.show_frame(self.model.range[0])

    async def apply_range(self) -> None:
        if not self._may_edit():
            return
        first, last = self.first_input.value, self.last_input.value
        try:
            start, stop = int(first), int(last) + 1
            if start != first or stop - 1 != last:
                raise ValueError
        except (TypeError, ValueError):
            self.say(f"the tracked range must be two whole frame numbers, got {first!r} "
                     f"and {last!r}")
            return
        await self._change(lambda: self.model.set_range(start, stop), long=True)
        if not self.model.range[0] <= self.frame < self.model.range[1]:
            self.show_frame(self.model.range[0])

    async def on_key(self, event) -> None:
        if not event.action.keydown or not (event.modifiers.ctrl or event.modifiers.meta):
            return
        key = str(event.key.name).lower()
        if key == "z":
            await self.undo()
        elif key == "y":
            await self.redo()

    async def open_other(self) -> None:
        """Serve another video instead; on failure this session stays as it is."""
        if not self._may_edit() or self.busy:
            return
        path = str(self.open_input.value or "")
        self.busy = True
        self.say(f"opening {path or 'the synthetic walk'} ...")
        try:
            await self.run_in_thread(lambda: self.workspace.open(path))
        except StudioError as exc:
            self.say(str(exc))
        finally:
            self.busy = False

    # ------------------------------------------------------------------ files
    async def export(self, extension: str) -> None:
        from nicegui import ui

        try:
            path = await self.run_in_thread(lambda: exports.export(self.model, extension))
        except StudioError as exc:
            self.say(str(exc))
            return
        name = self.files.add(path)
        self.say(f"wrote {path}")
        ui.download(f"/studio/files/{name}")

    def download_springs(self) -> None:
        from nicegui import ui

        name = self.files.add(self.model.save())
        ui.download(f"/studio/files/{name}")
