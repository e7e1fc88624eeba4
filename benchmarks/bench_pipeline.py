"""The closed loop S1..S8 on the default can (one touch, baseline scorer): real-time rate and stage times.

Prints `name: value unit` lines. One run (a run takes a minute or two); the stage compute
times are what S1, S2's planning, and S4..S7 cost inside the simulation.
Run: python benchmarks/bench_pipeline.py [dnn]
"""

import sys

from systems.pipeline import PipelineConfig, run_pipeline
from systems.station import StationConfig

if __name__ == "__main__":
    scorer = sys.argv[1] if len(sys.argv) > 1 else "baseline"
    result = run_pipeline(PipelineConfig(station=StationConfig(), touches=1, scorer=scorer))
    print(f"pipeline_real_time_rate_{scorer}: {result.real_time_rate:.2f} x")
    print(f"pipeline_wall_time_{scorer}: {result.wall_time:.1f} s")
    print(f"pipeline_sim_time_{scorer}: {result.sim_time:.1f} s")
    for record in result.report.stages:
        if record.wall > 0:
            print(f"pipeline_stage_compute_{record.stage}: {record.wall:.2f} s")
    print(f"pipeline_lifted_{scorer}: {int(result.lifted)} bool")
