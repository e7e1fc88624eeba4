"""Meshcat recordings written as one self-contained HTML file that plays offline.

Meshcat's `StaticHtml()` inlines the scene, the recorded animation and the
viewer's JavaScript, so the file needs no server and no network.
"""

from __future__ import annotations

import base64
import re
from pathlib import Path

from pydrake.geometry import Meshcat

from vhgrasp.atomic import atomic_write_text


def make_meshcat() -> Meshcat:
    """A Meshcat server on a free port of this machine only (localhost: a recording or a live
    view is not offered to the network)."""
    from pydrake.geometry import MeshcatParams

    return Meshcat(MeshcatParams(host="localhost", show_stats_plot=False))


class ReplayRecorder:
    """Records what a MeshcatVisualizer draws during a simulation.

    Usage: `recorder = ReplayRecorder(station.visualizer, station.meshcat)`;
    `recorder.start()` before `simulator.AdvanceTo`, then `recorder.save(path)`.
    """

    def __init__(self, visualizer, meshcat: Meshcat):
        if visualizer is None or meshcat is None:
            raise ValueError("no Meshcat visualizer to record: build the station with a meshcat "
                             "(build_station(config, meshcat=make_meshcat()))")
        self.visualizer = visualizer
        self.meshcat = meshcat
        self._recording = False

    def start(self) -> None:
        self.visualizer.StartRecording(set_transforms_while_recording=False)
        self._recording = True

    def save(self, path: str | Path, knowledge=None) -> Path:
        """Stops recording, publishes the animation and writes the HTML file atomically.

        With `knowledge` (a `systems.layers.RunKnowledge`) the replay also shows what the robot
        knew, layer by layer from the time it knew it, with a colour legend, and opens looking
        at the object."""
        if not self._recording:
            raise RuntimeError("ReplayRecorder.save() called before start()")
        self.visualizer.StopRecording()
        shown = None
        if knowledge is not None:
            from systems.layers import draw_knowledge, frame_the_work

            shown = draw_knowledge(self.meshcat, knowledge, self.visualizer.get_mutable_recording())
            frame_the_work(self.meshcat, knowledge)
        self.visualizer.PublishRecording()
        self._recording = False
        html = self.meshcat.StaticHtml()
        if shown is not None:
            from systems.layers import with_legend

            html = with_legend(html, shown)
        return atomic_write_text(path, html)


def replay_commands(html: str) -> list[bytes]:
    """The Meshcat commands a replay's HTML carries (msgpack bytes, in order): what a test or a
    user can search for a path, e.g. ``any(b"/vhgrasp/estimate" in c for c in commands)``."""
    return [base64.b64decode(blob) for blob in
            re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)]


def visibility_keys(html: str) -> dict[str, list[tuple[float, bool]]]:
    """Per path, the (time [s], visible) keys of the replay's animation."""
    import msgpack

    keys: dict[str, list[tuple[float, bool]]] = {}
    for command in replay_commands(html):
        if b"set_animation" not in command:
            continue
        message = msgpack.unpackb(command, raw=False)
        for animation in message.get("animations", []):
            clip = animation["clip"]
            for track in clip["tracks"]:
                if track["name"] == ".visible":
                    keys[animation["path"]] = [(key["time"] / clip["fps"], bool(key["value"])) for key in track["keys"]]
    return keys


CHROMIUM_FLAGS = ("--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--enable-logging=stderr", "--v=0")


def screenshot_replay(html: str | Path, png: str | Path, size: tuple[int, int] = (1280, 800),
                      seconds: float = 10.0, browser: str | None = None) -> list[str]:
    """A PNG of a replay as headless Chromium shows it after `seconds` of (virtual) playing.

    Returns the page's console lines (JavaScript errors among them). Needs Debian's `chromium`
    (scripts/check_system_libs.sh installs it)."""
    import shutil
    import subprocess

    browser = browser or shutil.which("chromium")
    if browser is None:
        raise FileNotFoundError("chromium is missing: run scripts/check_system_libs.sh as root, or "
                                "sudo apt-get install -y chromium")
    html, png = Path(html).resolve(), Path(png)
    run = subprocess.run([browser, *CHROMIUM_FLAGS, f"--window-size={size[0]},{size[1]}",
                          f"--virtual-time-budget={int(seconds * 1000)}", f"--screenshot={png.resolve()}",
                          html.as_uri()], capture_output=True, text=True, timeout=120)
    if not png.is_file():
        raise RuntimeError(f"chromium wrote no screenshot of {html} (exit {run.returncode}): {run.stderr[-300:]}")
    return [line for line in run.stderr.splitlines() if ":CONSOLE" in line]
