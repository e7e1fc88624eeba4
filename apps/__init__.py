"""The applications: the `vhgrasp` commands, the one floor that imports both of the others.

The code stands on three floors, each importing only the ones below it:

    apps/      the commands (`vhgrasp world`, `reconstruct`, `run`, `demo`, `generate`, `train`,
               `evaluate`, `objects`): cli.py parses the options, builds the scenario and calls
               the typed function that does the command's work; the modules beside it are the
               work that needs the station and the algorithms together and is neither a
               LeafSystem nor an algorithm
    systems/   Drake LeafSystems and the Diagram builders (import vhgrasp, never apps)
    vhgrasp/   algorithms as plain functions and classes (never import systems or apps); where
               an algorithm needs the station (an observation, the arm's kinematics) it takes
               a callable that the application passes in

Options and their parsing (argparse) are the commands' alone: the floors below take typed
values and config dataclasses.

Named `apps` because each module is a program's top, not a library: nothing under systems/ or
vhgrasp/ may import it (tests/test_layers_of_the_code.py parses every module and checks).

    cli.py              the `vhgrasp` entry point (pyproject.toml's console script)
    generate.py, train.py, evaluate.py
                        the options of `vhgrasp generate`, `train` and `evaluate` and the config
                        each makes of them (cli.py builds the parser of them)
    argument_types.py   the options' argparse types (a number in its range)
    world.py            `vhgrasp world`: the station with a scripted arm and hand
    reconstruct.py      `vhgrasp reconstruct`: S1..S3 of one scene (and the observation that
                        `vhgrasp evaluate` and the training scenes start from)
    scenes.py           `vhgrasp generate`'s per-scene work: S1..S5 and the ground-truth labels
    lift_evaluation.py  `vhgrasp evaluate --mode lift`: the closed loop over objects and trials
    replay_screenshot.py  `python -m apps.replay_screenshot`: a replay's picture in headless Chromium
"""
