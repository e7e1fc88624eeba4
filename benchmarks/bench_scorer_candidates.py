"""The network candidates of configs/networks/ (issue 32, "choose the network by measurement"): cost
and speed of one forward pass of the scorer on the CPU, per grasp.

    .venv/bin/python benchmarks/bench_scorer_candidates.py [--repeats 7] [--batch 100] [--no-compile] \
        [--candidates fig3,narrow,grid24,strided]

For each candidate (a `TrainConfig` YAML: its `network` on its `feature_config`'s grid, built as
`vhgrasp train` builds it) it prints, as `name: value unit` lines, medians over the repeats:

* `<name>_mflop_per_grasp`: counted by `torch.utils.flop_counter.FlopCounterMode` on a forward pass
  (2 FLOP per multiply-add of the convolutions and the linear layers; biases, activations and the
  pool, well under 1 % of it, are not counted);
* `<name>_<form>_<precision>_<k>thread_ms_per_grasp`: milliseconds per grasp of a batch of `--batch`
  grids (random values: the cost does not depend on them) in eval mode under `torch.inference_mode`,
  with `torch.set_num_threads(k)` for k = 1 and 2; form `eager` (PyTorch as `score()` runs it,
  channels_last_3d), `compiled` (`torch.compile`, inductor's default mode), `onnxruntime` (the
  network exported to ONNX, run by ONNX Runtime's CPU provider with k intra-op threads) or
  `openvino` (`openvino.convert_model`, compiled for the CPU with k inference threads);
  precision `float32` or `bfloat16` (autocast, as `score(precision="bfloat16")`; OpenVINO's
  inference precision hint); the exported forms take contiguous (N, C, n, n, n) arrays, made
  outside the timing (the features are written channel-last, so a decision would pay a copy);
  they are timed where their package is installed (`pip install -e '.[runtimes]'`);
* `<name>_<form>_<precision>_<k>thread_gflops`: the FLOP/s that reaches, to set against what the
  cores reach on a large matrix product (`matmul_<precision>_<k>thread_gflops`, 1024 x 1024 by
  1024 x 1024, in the same rounds) and against `cpu_peak_float32_per_core_assumed` (the vector FMA
  width of the CPU's flags, two FMA units, at the clock /proc/cpuinfo reports: an assumption; a
  virtual machine reports its base clock, and a boosted core passes that figure);
* `<name>_..._ratio_to_fig3`: the candidate's time over Fig. 3's, the median of the ratios within a
  repeat;
* `<name>_<form>_<k>thread_bfloat16_speedup`, `<name>_<precision>_<k>thread_compiled_speedup`: what
  bfloat16 and compiling gain (float32 over bfloat16, eager over compiled; paired within a repeat;
  below 1: a loss);
* `<name>_bfloat16_max_abs_diff`: the largest change of P_G that bfloat16 makes on the batch;
  `<name>_<form>_<precision>_max_abs_diff`: the same for each exported form against eager float32.

The machine's two cores are shared with other jobs: the absolute times are noisy (each wall time
includes waiting for them). The candidates, forms, precisions and thread counts therefore run
interleaved within each repeat (one batch each, in turn), so that a change of load falls on all of
them alike and the ratios between candidates are fair; `load_average_1min` says how loaded it was.
The first run compiles each candidate (about 5-20 s each; inductor caches it for the next runs).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from vhgrasp.config import load_config
from vhgrasp.learning.scorer import GraspScorer
from vhgrasp.learning.train import scorer_config_for
from vhgrasp.learning.train_config import TrainConfig

NETWORKS = Path(__file__).resolve().parents[1] / "configs" / "networks"
REFERENCE = "fig3"
THREADS = (1, 2)
PRECISIONS = ("float32", "bfloat16")
EXPORTED_FORMS = {name: importlib.util.find_spec(name) is not None for name in ("onnxruntime", "openvino")}


def cpu_flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    line = next((line for line in text.splitlines() if line.startswith("flags")), "")
    return set(line.partition(":")[2].split())


def cpu_mhz() -> float | None:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    line = next((line for line in text.splitlines() if line.startswith("cpu MHz")), None)
    return float(line.partition(":")[2]) if line else None


def peak_float32_gflops_per_core(flags: set[str], mhz: float | None) -> float | None:
    """Two FMA units of the widest vector the flags name: 2 x 2 x lanes FLOP per cycle."""
    lanes = 16 if "avx512f" in flags else 8 if "fma" in flags else None
    return None if lanes is None or mhz is None else 2 * 2 * lanes * mhz / 1e3


class Candidate:
    """One network of configs/networks/: its model, its input batch and its forward passes."""

    def __init__(self, path: Path, batch: int, compile_forms: bool):
        self.name = path.stem
        config = load_config(TrainConfig, filename=path)
        self.scorer_config = scorer_config_for(config)
        torch.manual_seed(0)
        self.model = GraspScorer(self.scorer_config).eval().to(memory_format=torch.channels_last_3d)
        n, channels = self.scorer_config.grid_size, self.scorer_config.in_channels
        rng = np.random.default_rng(0)
        grids = rng.uniform(-1.0, 1.0, size=(batch, channels, n, n, n)).astype(np.float32)
        grids[:, 1:] = np.abs(grids[:, 1:])  # the distance channel lies in [0, 1]
        self.grids = torch.from_numpy(grids).contiguous(memory_format=torch.channels_last_3d)
        self.codes = torch.from_numpy(rng.normal(size=(batch, self.scorer_config.pose_size)).astype(np.float32))
        self.forms = {("eager", precision): self._forward(precision) for precision in PRECISIONS}
        self.compile_seconds = {}
        if compile_forms:
            for precision in PRECISIONS:
                started = time.perf_counter()
                compiled = torch.compile(self._forward(precision), dynamic=False)
                with torch.inference_mode():
                    compiled(self.grids, self.codes)  # compiles
                self.compile_seconds[precision] = time.perf_counter() - started
                self.forms[("compiled", precision)] = compiled
        self.arrays = (np.ascontiguousarray(grids), np.ascontiguousarray(self.codes.numpy()))
        self.exported: dict[tuple[str, str], object] = {}  # form -> a builder of a runner for k threads
        self._runners: dict[tuple[str, str, int], object] = {}
        self._onnx_path: Path | None = None  # the export, made by the first ONNX Runtime runner
        self._openvino_model = None  # the conversion, made by the first OpenVINO runner
        if EXPORTED_FORMS["onnxruntime"]:
            self.exported[("onnxruntime", "float32")] = self._onnxruntime_runner
        if EXPORTED_FORMS["openvino"]:
            for precision in PRECISIONS:
                self.exported[("openvino", precision)] = (
                    lambda threads, precision=precision: self._openvino_runner(threads, precision))

    def _onnxruntime_runner(self, threads: int):
        import onnxruntime

        if self._onnx_path is None:
            self._onnx_path = Path(tempfile.mkdtemp()) / f"{self.name}.onnx"
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice
                torch.onnx.export(self.model, tuple(torch.from_numpy(a) for a in self.arrays), self._onnx_path,
                                  input_names=["grids", "codes"], output_names=["logits"], dynamo=False)
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads, options.inter_op_num_threads = threads, 1
        session = onnxruntime.InferenceSession(self._onnx_path, options, providers=["CPUExecutionProvider"])
        grids, codes = self.arrays
        return lambda: session.run(None, {"grids": grids, "codes": codes})[0]

    def _openvino_runner(self, threads: int, precision: str):
        import openvino

        if self._openvino_model is None:
            self._openvino_model = openvino.convert_model(
                self.model, example_input=tuple(torch.from_numpy(a) for a in self.arrays))
        hint = {"float32": "f32", "bfloat16": "bf16"}[precision]
        compiled = openvino.Core().compile_model(self._openvino_model, "CPU", {
            "INFERENCE_NUM_THREADS": threads, "INFERENCE_PRECISION_HINT": hint, "PERFORMANCE_HINT": "LATENCY"})
        request = compiled.create_infer_request()
        grids, codes = self.arrays
        return lambda: next(iter(request.infer([grids, codes]).values()))

    def exported_runner(self, form: tuple[str, str], threads: int):
        key = (*form, threads)
        if key not in self._runners:
            self._runners[key] = self.exported[form](threads)
        return self._runners[key]

    def exported_max_abs_diff(self, form: tuple[str, str]) -> float:
        with torch.inference_mode():
            reference = torch.sigmoid(self.forms[("eager", "float32")](self.grids, self.codes).float()).numpy()
        logits = np.asarray(self.exported_runner(form, THREADS[-1])(), np.float64).reshape(-1)
        return float(np.abs(1.0 / (1.0 + np.exp(-logits)) - reference).max())

    def _forward(self, precision: str):
        model = self.model

        def forward(grids, codes):
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bfloat16"):
                return model(grids, codes)

        return forward

    def mflop_per_grasp(self) -> float:
        with torch.inference_mode(), FlopCounterMode(display=False) as counter:
            self.model(self.grids[:1], self.codes[:1])
        return counter.get_total_flops() / 1e6

    def bfloat16_max_abs_diff(self) -> float:
        with torch.inference_mode():
            p32 = torch.sigmoid(self.forms[("eager", "float32")](self.grids, self.codes).float())
            p16 = torch.sigmoid(self.forms[("eager", "bfloat16")](self.grids, self.codes).float())
        return float((p32 - p16).abs().max())

    def seconds(self, form: tuple[str, str], threads: int) -> float:
        if form in self.exported:
            run = self.exported_runner(form, threads)
            started = time.perf_counter()
            run()
            return time.perf_counter() - started
        function = self.forms[form]
        with torch.inference_mode():
            started = time.perf_counter()
            function(self.grids, self.codes)
            return time.perf_counter() - started


def matmul_seconds(precision: str, size: int = 1024) -> float:
    """One product of two `size` x `size` matrices: 2 size^3 FLOP at the cores' best."""
    dtype = torch.float32 if precision == "float32" else torch.bfloat16
    a = torch.ones(size, size, dtype=dtype)
    started = time.perf_counter()
    torch.mm(a, a)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=7, help="rounds of one batch per candidate, form and setting")
    parser.add_argument("--batch", type=int, default=100, help="grasps per forward pass")
    parser.add_argument("--candidates", default=None,
                        help=f"names of {NETWORKS.relative_to(NETWORKS.parents[1])}/*.yaml, comma-separated "
                             "(default: all)")
    parser.add_argument("--no-compile", action="store_true", help="eager PyTorch only")
    args = parser.parse_args()

    names = args.candidates.split(",") if args.candidates else sorted(p.stem for p in NETWORKS.glob("*.yaml"))
    names = sorted(names, key=lambda name: (name != REFERENCE, name))  # the reference first
    compile_forms = not args.no_compile
    # Every candidate's forward runs one code object (GraspScorer.forward): each candidate and
    # precision is a recompile of it, static in its shapes (dynamic ones would be slower and fail to
    # lower 3D convolutions of symbolic sizes), more than dynamo's default limit of 8.
    torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, 4 * len(names) * len(PRECISIONS))
    if compile_forms:
        try:  # a compiler and inductor for this CPU
            probe = torch.compile(lambda x: torch.relu(x) * 2)
            probe(torch.ones(4))
        except Exception as error:  # noqa: BLE001 - any failure means: no compiled form here
            print(f"# torch.compile failed ({type(error).__name__}: {str(error)[:200]}); eager only")
            compile_forms = False
    torch.set_num_threads(THREADS[-1])
    candidates = [Candidate(NETWORKS / f"{name}.yaml", args.batch, compile_forms) for name in names]
    forms = list(candidates[0].forms) + list(candidates[0].exported)
    for name, present in EXPORTED_FORMS.items():
        if not present:
            print(f"# {name} is not installed: its form is not timed (pip install -e '.[runtimes]')")

    flags = cpu_flags()
    peak = peak_float32_gflops_per_core(flags, cpu_mhz())
    print(f"batch: {args.batch} grasps")
    print(f"repeats: {args.repeats} count")
    print(f"compiled_form_timed: {int(compile_forms)} bool")
    print(f"cpu_bfloat16_instructions: {int(bool({'avx512_bf16', 'amx_bf16'} & flags))} bool")
    if peak is not None:
        print(f"cpu_peak_float32_per_core_assumed: {peak:.0f} GFLOP/s")

    # Warm-up of every form at every thread count (thread pools, oneDNN's kernels, a recompile).
    for threads in THREADS:
        torch.set_num_threads(threads)
        for candidate in candidates:
            for form in forms:
                candidate.seconds(form, threads)
        for precision in PRECISIONS:
            matmul_seconds(precision)
    times = {(c.name, form, threads): [] for c in candidates for form in forms for threads in THREADS}
    matmul = {(precision, threads): [] for precision in PRECISIONS for threads in THREADS}
    for _ in range(args.repeats):
        for threads in THREADS:
            torch.set_num_threads(threads)
            for form in forms:
                for candidate in candidates:
                    times[(candidate.name, form, threads)].append(candidate.seconds(form, threads))
            for precision in PRECISIONS:
                matmul[(precision, threads)].append(matmul_seconds(precision))
    load = os.getloadavg()[0]
    for (precision, threads), seconds in matmul.items():
        gflops = 2 * 1024**3 / statistics.median(seconds) / 1e9
        print(f"matmul_{precision}_{threads}thread_gflops: {gflops:.1f} GFLOP/s")

    for candidate in candidates:
        name = candidate.name
        mflop = candidate.mflop_per_grasp()
        print(f"{name}_parameters: {candidate.model.parameter_count()} count")
        print(f"{name}_grid_size: {candidate.scorer_config.grid_size} voxels")
        print(f"{name}_mflop_per_grasp: {mflop:.1f} MFLOP")
        print(f"{name}_bfloat16_max_abs_diff: {candidate.bfloat16_max_abs_diff():.4f} P_G")
        for kind, precision in candidate.exported:
            print(f"{name}_{kind}_{precision}_max_abs_diff: {candidate.exported_max_abs_diff((kind, precision)):.2e} P_G")
        for precision, seconds in candidate.compile_seconds.items():
            print(f"{name}_compile_{precision}_s: {seconds:.1f} s")
        for (kind, precision) in forms:
            for threads in THREADS:
                key = f"{name}_{kind}_{precision}_{threads}thread"
                seconds = times[(name, (kind, precision), threads)]
                per_grasp = statistics.median(seconds) / args.batch
                print(f"{key}_ms_per_grasp: {per_grasp * 1e3:.3f} ms")
                print(f"{key}_gflops: {mflop * 1e6 / per_grasp / 1e9:.1f} GFLOP/s")
                if name != REFERENCE and REFERENCE in names:
                    reference = times[(REFERENCE, (kind, precision), threads)]
                    ratio = statistics.median(a / b for a, b in zip(seconds, reference))
                    print(f"{key}_ratio_to_{REFERENCE}: {ratio:.2f} x")
        # Within a repeat, paired: what bfloat16 and compiling each gain.
        for threads in THREADS:
            def paired(slow, fast):
                pairs = zip(times[(name, slow, threads)], times[(name, fast, threads)])
                return statistics.median(a / b for a, b in pairs)

            for kind in sorted({kind for kind, _ in forms}):
                if (kind, "bfloat16") in forms and (kind, "float32") in forms:
                    print(f"{name}_{kind}_{threads}thread_bfloat16_speedup: "
                          f"{paired((kind, 'float32'), (kind, 'bfloat16')):.2f} x")
                if kind not in ("eager", "compiled"):
                    for precision in PRECISIONS:
                        if (kind, precision) in forms:
                            print(f"{name}_{kind}_{precision}_{threads}thread_speedup_over_eager: "
                                  f"{paired(('eager', precision), (kind, precision)):.2f} x")
            if ("compiled", "float32") in forms:
                for precision in PRECISIONS:
                    print(f"{name}_{precision}_{threads}thread_compiled_speedup: "
                          f"{paired(('eager', precision), ('compiled', precision)):.2f} x")
    print(f"load_average_1min: {load:.2f} jobs")


if __name__ == "__main__":
    main()
