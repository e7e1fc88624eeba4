"""Simulation robustness: the station with random objects, poses and scales, and what goes wrong.

Each draw takes an object of ../shared/objects (or the procedural set when the folder is
absent), a random variant of it (`ObjectLibrary.load(name, seed)`: yaw and scale), a random
spot and yaw on the table in front of the robot, builds the station, lets the object settle
with the arm at home, and closes and opens the hand in the air. Counted (goal: zero each):

* nan_states: a non-finite plant state at any check;
* through_table: the object's lowest point more than 5 mm below the table top;
* left_workspace: the object off the table top or more than 10 cm from where it was put;
* solver_failures: the simulator raised (Drake's contact solver reports non-convergence so);
* refused_objects: the draw's object variant was refused on load (ObjectError), reported
  with its reason rather than simulated.

Prints `name: value unit` lines; each failing draw is listed on stderr (object, seed, what
happened), so that it can be reproduced. Run: python benchmarks/bench_sim_robustness.py
[--draws N] (default 200; 2.3 s a draw, median of 5, on the 2-core development machine).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from systems.station import StationConfig, build_station
from vhgrasp.scene.objects import ObjectError, ObjectLibrary
from vhgrasp.paths import shared_objects_dir

SETTLE_SECONDS = 1.0
HAND_SECONDS = 0.5
CHECK_PERIOD = 0.1  # s of simulated time between state checks
BELOW_TABLE_TOLERANCE = 0.005  # m
MAX_DRIFT = 0.10  # m
PLACEMENT_X, PLACEMENT_Y = (0.58, 0.74), (-0.28, -0.12)  # where the pipeline's objects rest, in reach


def draw_configs(draws: int, seed: int, library: ObjectLibrary) -> list[StationConfig]:
    rng = np.random.default_rng(seed)
    names = library.names()
    configs = []
    for _ in range(draws):
        configs.append(dataclasses.replace(
            StationConfig(), object_name=str(rng.choice(names)),
            objects_dir=None if library.objects_dir is None else str(library.objects_dir),
            object_seed=int(rng.integers(0, 2**31 - 1)),
            object_xy=(float(rng.uniform(*PLACEMENT_X)), float(rng.uniform(*PLACEMENT_Y))),
            object_yaw=float(rng.uniform(0, 2 * np.pi))))
    return configs


def run_draw(config: StationConfig, library: ObjectLibrary) -> list[str]:
    """What went wrong in one draw (empty: nothing). Raises ObjectError for a refused object."""
    grasp_object = library.load(config.object_name, seed=config.object_seed)
    station = build_station(config, grasp_object=grasp_object)
    context = station.diagram.CreateDefaultContext()
    station.diagram.GetInputPort("arm.position_command").FixValue(context, np.asarray(config.robot.arm_home))
    hand = station.diagram.GetInputPort("hand.motor_command")
    hand.FixValue(context, np.zeros(2))
    simulator = Simulator(station.diagram, context)
    plant_context = station.plant_context(context)
    vertices = np.asarray(grasp_object.mesh.vertices)
    (cx, cy), (sx, sy, _) = config.table.centre_xy, config.table.size
    placed = np.asarray(config.object_xy)
    problems: list[str] = []
    schedule = [(SETTLE_SECONDS, 0.0), (HAND_SECONDS, 1.0), (HAND_SECONDS, 0.0)]
    for duration, closure in schedule:
        hand.FixValue(context, np.full(2, closure))
        end = context.get_time() + duration
        while context.get_time() < end - 1e-9:
            try:
                simulator.AdvanceTo(min(end, context.get_time() + CHECK_PERIOD))
            except Exception as error:  # a solver failure ends the draw
                return problems + [f"solver_failure at t={context.get_time():.2f} s: "
                                   f"{type(error).__name__}: {str(error).splitlines()[0][:160]}"]
            state = station.plant.GetPositionsAndVelocities(plant_context)
            if not np.all(np.isfinite(state)):
                return problems + [f"nan_state at t={context.get_time():.2f} s"]
            X_WO = station.object_pose(context)
            lowest = float((vertices @ X_WO.rotation().matrix().T + X_WO.translation())[:, 2].min())
            xy = X_WO.translation()[:2]
            if lowest < -BELOW_TABLE_TOLERANCE and "through_table" not in " ".join(problems):
                problems.append(f"through_table at t={context.get_time():.2f} s: lowest point {lowest * 1000:.1f} mm")
            off_table = abs(xy[0] - cx) > sx / 2 or abs(xy[1] - cy) > sy / 2
            drift = float(np.linalg.norm(xy - placed))
            if (off_table or drift > MAX_DRIFT) and "left_workspace" not in " ".join(problems):
                problems.append(f"left_workspace at t={context.get_time():.2f} s: moved {drift * 100:.1f} cm")
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--draws", type=int, default=200, help="random object / pose / scale draws (default 200)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the draws")
    args = parser.parse_args(argv)
    if args.draws < 1:
        parser.error("--draws must be >= 1")
    library = ObjectLibrary(shared_objects_dir())
    counts = dict.fromkeys(("nan_state", "through_table", "left_workspace", "solver_failure", "refused_object"), 0)
    seconds = []
    for i, config in enumerate(draw_configs(args.draws, args.seed, library)):
        start = time.perf_counter()
        try:
            problems = run_draw(config, library)
        except ObjectError as error:
            problems = [f"refused_object: {error}"]
        seconds.append(time.perf_counter() - start)
        for problem in problems:
            counts[problem.split(" ")[0].rstrip(":")] += 1
            print(f"draw {i}: {config.object_name} seed {config.object_seed} at "
                  f"({config.object_xy[0]:.3f}, {config.object_xy[1]:.3f}): {problem}", file=sys.stderr)
    print(f"sim_robustness_draws: {args.draws} draws")
    print(f"sim_robustness_nan_states: {counts['nan_state']} draws")
    print(f"sim_robustness_through_table: {counts['through_table']} draws")
    print(f"sim_robustness_left_workspace: {counts['left_workspace']} draws")
    print(f"sim_robustness_solver_failures: {counts['solver_failure']} draws")
    print(f"sim_robustness_refused_objects: {counts['refused_object']} draws")
    print(f"sim_robustness_seconds_per_draw: {float(np.median(seconds)):.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
