"""Meshcat recordings written as one self-contained HTML file that plays offline.

Meshcat's `StaticHtml()` inlines the scene, the recorded animation and the
viewer's JavaScript, so the file needs no server and no network.
"""

from __future__ import annotations

from pathlib import Path

from pydrake.geometry import Meshcat

from vhgrasp.atomic import atomic_write_text


def make_meshcat() -> Meshcat:
    """A Meshcat server on a free local port (only used while recording)."""
    return Meshcat()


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

    def save(self, path: str | Path) -> Path:
        """Stops recording, publishes the animation and writes the HTML file atomically."""
        if not self._recording:
            raise RuntimeError("ReplayRecorder.save() called before start()")
        self.visualizer.StopRecording()
        self.visualizer.PublishRecording()
        self._recording = False
        html = self.meshcat.StaticHtml()
        return atomic_write_text(path, html)
