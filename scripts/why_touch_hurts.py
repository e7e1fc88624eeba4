"""Why a touch turns a success into a failure: the trials of an fc report where the scorer
succeeds after FROM touches and fails after TO touches (and, for contrast, the reverse), each
observation made again exactly as the report made it, and measured.

    .venv/bin/python scripts/why_touch_hurts.py out/table1_paper_kinds_noise \\
        --scenario configs/paper_kinds_evaluation.yaml --scorer dnn --out out/why_touch_hurts_noise.json

The report's `trials.csv` names each trial's object, object seed and selected poses; the run's
largest touch count (`--most-touches`, the report's by default) makes the one touch sequence
of which each count takes the first k (`vhgrasp.evaluation.evaluate`), so the estimates here
are the report's. Per trial, with c the first contact and G_k the grasp selected after k
touches:

* ``contact_to_grasp``: |c - centre of G_TO| [m]: whether the touch was near where the hand closed;
* ``view_offset_at_contact``: |the camera-only GPIS mean| at c (in the GPIS's units, not a
  metric distance): how far from its 0-level sight alone put the touched surface, large where
  the unseen side's estimate bulged away from it;
* ``estimate_error_near_grasp_from`` / ``_to``: the mean |true signed distance| [m] of the
  estimate's surface within 6 cm of G_TO's centre, after FROM and after TO touches: whether the
  touch made the surface under the selected grasp better or worse;
* ``std_at_grasp_from`` / ``_to``: the GPIS standard deviation at G_TO's centre;
* the report's score and P_G of both selections.

The summary counts the trials by whether the touch made the estimate near the grasp worse
(``estimate_worse``) and by whether the contact was within 5 cm of the grasp.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

NEAR = 0.06  # m: the estimate's surface within this of the grasp centre is what the hand meets


def _trials(report: Path) -> dict:
    """(object, trial) -> {touches: {scorer: row}} of the report's trials.csv."""
    table: dict = defaultdict(lambda: defaultdict(dict))
    with open(report / "trials.csv", newline="", encoding="utf-8") as handle:
        for row in csv.DictReader(handle):
            table[(row["object"], int(row["trial"]))][int(row["touches"])][row["scorer"]] = row
    return table


def _pose(text: str) -> np.ndarray | None:
    from vhgrasp.evaluation.evaluate import parse_pose_text

    return parse_pose_text(text) if text else None


def _estimate_error_near(gpis, truth, centre: np.ndarray, resolution: int = 48) -> float:
    import trimesh

    mesh = gpis.surface_mesh(resolution)
    near = mesh.vertices[np.linalg.norm(mesh.vertices - centre, axis=1) < NEAR]
    if len(near) == 0:
        return float("nan")
    return float(np.mean(np.abs(trimesh.proximity.signed_distance(truth, near))))


def measure(key, rows, scenario, scorer: str, low: int, high: int, most: int) -> dict:
    from apps.reconstruct import observe

    name, trial = key
    seed = int(rows[low][scorer]["object_seed"])
    station = dataclasses.replace(scenario.station, object_name=name, object_seed=seed)
    observation = observe(station, most, seed)
    before, after = observation.after_touches(low), observation.after_touches(high)
    X_high = _pose(rows[high][scorer]["selected_pose"])
    record = {"object": name, "trial": trial, "object_seed": seed,
              "p_g_from": float(rows[low][scorer]["p_g"]), "p_g_to": float(rows[high][scorer]["p_g"] or "nan"),
              "score_from": float(rows[low][scorer]["selected_score"] or "nan"),
              "score_to": float(rows[high][scorer]["selected_score"] or "nan"),
              "contacts_to": int(len(np.asarray(after.contacts).reshape(-1, 3)))}
    contacts = np.asarray(after.contacts, float).reshape(-1, 3)
    new_contacts = contacts[len(np.asarray(before.contacts).reshape(-1, 3)):]
    if X_high is not None:
        centre = X_high[:3, 3]
        record["estimate_error_near_grasp_from"] = _estimate_error_near(before.gpis, observation.truth, centre)
        record["estimate_error_near_grasp_to"] = _estimate_error_near(after.gpis, observation.truth, centre)
        record["std_at_grasp_from"] = float(np.sqrt(max(before.gpis.variance(centre[None])[0], 0.0)))
        record["std_at_grasp_to"] = float(np.sqrt(max(after.gpis.variance(centre[None])[0], 0.0)))
        if len(new_contacts):
            record["contact_to_grasp"] = float(np.min(np.linalg.norm(new_contacts - centre, axis=1)))
    if len(new_contacts):
        record["view_offset_at_contact"] = float(np.abs(before.gpis.mean(new_contacts[:1])[0]))
    return record


def groups_of(table: dict, scorer: str, low: int, high: int) -> tuple[list, list]:
    """The (object, trial) keys whose `scorer` succeeds after `low` touches and fails after
    `high` (the touch hurt), and the reverse (it helped), sorted."""
    def success(rows, touches):
        return rows.get(touches, {}).get(scorer, {}).get("success") == "True"

    def measured(rows):
        return scorer in rows.get(low, {}) and scorer in rows.get(high, {})

    hurt = sorted(k for k, r in table.items() if measured(r) and success(r, low) and not success(r, high))
    helped = sorted(k for k, r in table.items() if measured(r) and success(r, high) and not success(r, low))
    return hurt, helped


def summarise(records: list[dict]) -> dict:
    def count(test):
        return sum(1 for r in records if test(r))

    worse = lambda r: r.get("estimate_error_near_grasp_to", np.nan) > r.get("estimate_error_near_grasp_from", np.nan)
    near = lambda r: r.get("contact_to_grasp", np.inf) < 0.05
    offsets = [r["view_offset_at_contact"] for r in records if "view_offset_at_contact" in r]
    return {"trials": len(records), "no_new_contact": count(lambda r: "view_offset_at_contact" not in r),
            "estimate_worse": count(worse), "contact_within_5cm": count(near),
            "estimate_worse_and_contact_near": count(lambda r: worse(r) and near(r)),
            "median_view_offset_at_contact_mm": float(np.median(offsets) * 1000) if offsets else None,
            "median_error_near_grasp_from_mm": float(np.nanmedian(
                [r.get("estimate_error_near_grasp_from", np.nan) for r in records]) * 1000) if records else None,
            "median_error_near_grasp_to_mm": float(np.nanmedian(
                [r.get("estimate_error_near_grasp_to", np.nan) for r in records]) * 1000) if records else None}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("report", type=Path, help="an fc report folder (its trials.csv)")
    parser.add_argument("--scenario", action="append", default=[], help="the report's scenario files, in order")
    parser.add_argument("--scorer", default="dnn")
    parser.add_argument("--from-touches", type=int, default=0)
    parser.add_argument("--to-touches", type=int, default=1)
    parser.add_argument("--most-touches", type=int, help="the run's largest touch count (default: the report's)")
    parser.add_argument("--out", type=Path, required=True, help="the JSON of the trials and the summary")
    args = parser.parse_args(argv)
    if not (args.report / "trials.csv").is_file():
        print(f"error: {args.report / 'trials.csv'} does not exist; give an fc report folder", file=sys.stderr)
        return 2
    from systems.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    table = _trials(args.report)
    most = args.most_touches or max(t for rows in table.values() for t in rows)
    low, high, scorer = args.from_touches, args.to_touches, args.scorer

    hurt, helped = groups_of(table, scorer, low, high)
    groups = {"hurt": hurt, "helped": helped}
    result = {"report": str(args.report), "scorer": scorer, "from": low, "to": high, "most_touches": most}
    for group, keys in groups.items():
        records = []
        for key in keys:
            if not table[key][high][scorer].get("selected_pose"):
                records.append({"object": key[0], "trial": key[1], "reason": table[key][high][scorer]["reason"]})
                continue
            records.append(measure(key, table[key], scenario, scorer, low, high, most))
            print(group, json.dumps(records[-1]), flush=True)
        result[group] = {"summary": summarise(records), "trials": records}
        print(group, json.dumps(result[group]["summary"]), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
