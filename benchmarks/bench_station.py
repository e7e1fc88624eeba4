"""Station speed: real-time rate while the hand closes (in the air and on the can), depth render time.

Prints `name: value unit` lines; medians over repeats. Run: python benchmarks/bench_station.py
"""

import statistics
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from apps.world import WorldScriptConfig, run_world
from systems.station import StationConfig, build_station

REPEATS = 3


def closing_rates() -> tuple[float, float, float]:
    """Real-time rates of the world script's stages: hand closing in the air, on the can, whole run."""
    script = WorldScriptConfig()
    air, on_object, whole = [], [], []
    for _ in range(REPEATS):
        result = run_world(StationConfig(), script)
        air.append(script.close_in_air / result.stage_times["close in the air"])
        on_object.append(script.close / result.stage_times["close on the object"])
        whole.append(result.real_time_rate)
    return statistics.median(air), statistics.median(on_object), statistics.median(whole)


def depth_render_seconds(renders: int = 15) -> float:
    station = build_station(StationConfig())
    context = station.diagram.CreateDefaultContext()
    station.diagram.GetInputPort("arm.position_command").FixValue(context, np.asarray(station.config.robot.arm_home))
    station.diagram.GetInputPort("hand.motor_command").FixValue(context, np.zeros(2))
    Simulator(station.diagram, context).AdvanceTo(0.1)
    plant_context = station.plant_context(context)
    port = station.diagram.GetOutputPort("camera.depth_image")
    port.Eval(context)  # the first render builds the VTK pipeline
    times = []
    for _ in range(renders):
        station.plant.SetPositions(plant_context, station.plant.GetPositions(plant_context))  # invalidates the image
        start = time.perf_counter()
        port.Eval(context)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


if __name__ == "__main__":
    air, on_object, whole = closing_rates()
    print(f"station_real_time_rate_hand_closing_in_air: {air:.2f} x")
    print(f"station_real_time_rate_hand_closing_on_object: {on_object:.2f} x")
    print(f"station_real_time_rate_world_script: {whole:.2f} x")
    print(f"depth_render_640x480: {depth_render_seconds() * 1000:.1f} ms")
