"""S2 tactile exploration: where to touch next (a simplified next-best-touch).

The paper (section IV, S2) chooses several points on the object's unseen sides
with a simplified form of its cost-aware next-best-touch. Here:

1. Candidates: points p spread evenly over the current GPIS mean surface, with
   outward normals n = -grad f / |grad f|. A touch is a straight fingertip
   approach through p, from a start point `standoff` before it, aimed at a point
   `aim_depth` behind one of the observed surface points: the one whose direction
   is closest to -n. Aiming there rather than along -n is what makes the touch
   meet the object: the unseen side of the estimate bulges out where the camera
   saw nothing, and a line along a bulge's normal passes beside the object.
   A point just behind the seen surface lies inside the object, so a line from
   outside to it must cross the true surface.
2. Feasibility: on the unseen side (the normal faces away from the camera),
   the approach within `max_normal_angle_deg` of -n (it enters the estimate at
   p), the contact above the table by a margin, the approach not pointing up
   from under the table, the start above the table.
3. Score: the information gain of a noisy f = 0 observation at the candidate,
   0.5 log(1 + var / contact_noise^2), minus `motion_cost_weight` times the
   distance from the previous start point (the first from `home_position`).
4. Greedy sequence: after each choice the GPIS is conditioned on a
   hypothetical contact at the expected point, so the next touch goes where
   the model is still uncertain.
5. Pitched fallback: when the arm cannot make enough of the candidates (`plan_touches`'
   `feasible`; on a low object every near-level line puts the hand into the table), the
   refused ones, and those only too low for step 2's table margins, are tried again from
   above, pitched down by each of
   `fallback_pitches_deg`: the line keeps the candidate's heading and passes through
   the aim point behind the observed surface that it meets first (the seen point
   farthest back along the heading, within `fallback_lateral` of the candidate's
   vertical plane). That point lies inside the object, and the line is higher before
   it, so the fingertip meets the object's back or top edge, never the table first (a
   steep line through the candidate itself, a bulge of the estimate centimetres behind
   the object, reaches the table first). The expected contact is where the line enters
   the estimate.

The score of step 3 is the paper's rule (`ExplorationConfig.rule = "variance"`). Two others
serve to measure it: "grasp_contacts", aimed at the decision, scores a candidate by what a
contact there tells of f at `targets`, the points where the fingers of the best grasps meet
the estimate (`vhgrasp.grasping.decision.grasp_contact_targets`): the mutual information
sum_t -0.5 log(1 - rho_tc^2), rho_tc^2 = cov(t, c)^2 / (var(t) (var(c) + noise^2)), with the
GPIS's posterior covariance (`Gpis.covariance`), minus the same motion cost; "random" takes the
feasible candidates in a random order (the floor a rule has to beat); "oracle" looks at the true
surface (`plan_touches`' `truth`, for evaluations only): it takes the candidate whose contact with
the true object the current estimate is farthest from (the largest |GPIS mean| there; touches that
would miss are never taken) and conditions on that true contact, the ceiling of a rule that
touches where the estimate is wrong.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from vhgrasp.perception.gpis import Gpis
from vhgrasp.perception.surface import farthest_point_sampling
from vhgrasp.perception.touch_rules import PAPER_RULE, TOUCH_RULES


@dataclass(frozen=True)
class ExplorationConfig:
    """Parameters of `plan_touches`.

    Args:
        mesh_resolution: grid points per axis of the GPIS mesh that candidates
            are sampled from.
        n_candidates: candidate contacts, spread evenly on that mesh.
        standoff: distance of the approach start outside the surface [m].
        table_z: height of the supporting plane [m].
        min_contact_height: a contact must lie this far above the table [m].
        min_start_height: an approach must start this far above the table [m].
        max_upward_direction: largest allowed z of the unit approach direction
            (a positive z approaches from below).
        unseen_only: keep only candidates whose normal faces away from the camera.
        aim_at_observed_surface: approach towards a point behind the observed surface
            (see the module docstring); False approaches along -n.
        aim_depth: how far behind an observed point the aim lies [m].
        max_travel: how far a touch goes from its start before it counts as no
            contact [m] (twice the standoff plus 5 cm: the estimate may bulge
            several centimetres beyond the object).
        max_normal_angle_deg: largest angle between the approach and -n.
        motion_cost_weight: score units (nats of information gain) per metre
            of fingertip travel between touch starts.
        seed: sampling seed.
        rule: which candidate is touched next: "variance" (the paper's), "grasp_contacts"
            (aimed at the best grasps' finger contacts: `plan_touches`' `targets`; without
            targets the paper's), "random" or "oracle" (with `plan_touches`' `truth`; see the
            module docstring).
        fallback_pitches_deg: downward pitches [deg] of the touch tried, in order, for a
            candidate the arm cannot make (module docstring, 5); () for none. Asked only
            with `plan_touches`' `feasible`.
        fallback_lateral: how far from the candidate's vertical plane a fallback's aim
            point may lie [m].
    """

    mesh_resolution: int = 40
    n_candidates: int = 400
    standoff: float = 0.05
    table_z: float = 0.0
    min_contact_height: float = 0.01
    min_start_height: float = 0.01
    max_upward_direction: float = 0.3
    unseen_only: bool = True
    aim_at_observed_surface: bool = True
    aim_depth: float = 0.01
    max_normal_angle_deg: float = 60.0
    max_travel: float = 0.15
    motion_cost_weight: float = 1.0
    seed: int = 0
    rule: str = PAPER_RULE
    fallback_pitches_deg: tuple[float, ...] = (30.0, 45.0, 60.0)
    fallback_lateral: float = 0.01

    def __post_init__(self) -> None:
        if any(not 0.0 < float(pitch) < 90.0 for pitch in self.fallback_pitches_deg):
            raise ValueError(f"exploration.fallback_pitches_deg must lie in (0, 90) degrees, got "
                             f"{list(self.fallback_pitches_deg)}; give downward pitches such as [30, 45, 60]")
        if self.rule not in TOUCH_RULES:
            raise ValueError(f"exploration.rule must be one of {', '.join(TOUCH_RULES)}, got {self.rule!r}; "
                             "use one of them")


@dataclass
class TouchCandidate:
    """A straight fingertip approach: from `start` along unit `direction`.

    expected_contact: where the GPIS mean surface predicts the contact [m].
    score: information gain minus weighted motion cost (higher is better).
    variance: GPIS variance at the expected contact when it was chosen.
    motion_cost: travel from the previous start [m].
    considered: (C, 3) the expected contacts of the candidates it was chosen among (why it went
        where it did, which the replay draws); None where it was not chosen by `plan_touches`.
    considered_scores: (C,) the rule's score of each of them (the chosen one's is `score`).
    """

    start: np.ndarray
    direction: np.ndarray
    expected_contact: np.ndarray
    score: float
    variance: float = float("nan")
    motion_cost: float = float("nan")
    considered: np.ndarray | None = None
    considered_scores: np.ndarray | None = None


def touch_candidates(
    gpis: Gpis, camera_position, params: ExplorationConfig = ExplorationConfig()
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Feasible candidate contacts (C, 3) on the GPIS mean surface, their outward normals
    and the unit approach directions (C, 3) that reach them (see the module docstring)."""
    points, normals, directions, high = _candidates(gpis, camera_position, params)
    return points[high], normals[high], directions[high]


def _candidates(gpis: Gpis, camera_position, params: ExplorationConfig):
    """The candidates of `touch_candidates` and those only too low for a near-level touch (the
    contact or its start within the table margins, which a pitched touch may clear: module
    docstring, 5): (points, normals, directions, high), `high` marking the former."""
    camera_position = np.asarray(camera_position, dtype=float).reshape(3)
    # On the GPIS's own 0-level surface: the flat face the support plane cuts is no surface the
    # GPIS estimates (its normals there are the GPIS gradient's, not the face's), and its area
    # would skew the spread of the candidates.
    mesh = gpis.surface_mesh(params.mesh_resolution, bounds=gpis.unfloored_bounds)
    samples, _ = trimesh.sample.sample_surface(
        mesh, 10 * params.n_candidates, seed=params.seed
    )
    points = samples[farthest_point_sampling(samples, params.n_candidates)]
    gradient = gpis.gradient(points)
    length = np.linalg.norm(gradient, axis=1)
    ok = length > 1e-12
    points, normals = points[ok], -gradient[ok] / length[ok, None]

    if params.aim_at_observed_surface:
        direction = _aim_behind_observed_points(gpis, points, normals, params)
    else:
        direction = -normals
    start = points - params.standoff * direction
    feasible = (
        (direction[:, 2] <= params.max_upward_direction)
        & (np.einsum("ij,ij->i", direction, -normals) >= np.cos(np.radians(params.max_normal_angle_deg)) - 1e-12)
    )
    if params.unseen_only:
        feasible &= np.einsum("ij,ij->i", normals, camera_position - points) < 0
    high = ((points[:, 2] > params.table_z + params.min_contact_height)
            & (start[:, 2] > params.table_z + params.min_start_height))[feasible]
    return points[feasible], normals[feasible], direction[feasible], high


def aim_points(gpis: Gpis, params: ExplorationConfig) -> np.ndarray:
    """(M, 3) the points touches aim at: each observed surface point moved `aim_depth` into the
    object (along the GPIS gradient, which points inwards)."""
    observed = gpis.observed_points
    gradient = gpis.gradient(observed)
    inward = gradient / np.maximum(np.linalg.norm(gradient, axis=1), 1e-12)[:, None]
    return observed + params.aim_depth * inward


def pitched_touch(gpis: Gpis, candidate: TouchCandidate, pitch_deg: float, aims: np.ndarray,
                  params: ExplorationConfig = ExplorationConfig(), step: float = 0.002) -> TouchCandidate | None:
    """`candidate`'s touch from above (module docstring, 5): its heading pitched down by
    `pitch_deg`, through the aim point of `aims` (`aim_points`) it meets first, from `standoff`
    before where the line enters the estimate; None when no aim point lies in the candidate's
    plane or the contact or the start would be too low."""
    heading = np.array([candidate.direction[0], candidate.direction[1], 0.0])
    if np.linalg.norm(heading) < 1e-6:  # a touch from straight above has no heading to pitch
        return None
    heading /= np.linalg.norm(heading)
    side = np.cross([0.0, 0.0, 1.0], heading)
    in_plane = np.abs((aims - candidate.expected_contact) @ side) <= params.fallback_lateral
    if not in_plane.any():
        return None
    aim = aims[in_plane][np.argmin(aims[in_plane] @ heading)]  # the first one along the heading
    pitch = np.radians(float(pitch_deg))
    direction = heading * np.cos(pitch) - np.array([0.0, 0.0, np.sin(pitch)])
    # Back from the aim along the line to where the estimate ends (f < 0: outside).
    back = np.arange(0.0, params.max_travel, step)
    f = gpis.mean(aim[None, :] - back[:, None] * direction)
    outside = np.flatnonzero(f < 0.0)
    if len(outside) == 0 or outside[0] == 0:
        return None
    k = outside[0]
    s = back[k - 1] + step * f[k - 1] / (f[k - 1] - f[k])  # linear between the last inside and first outside
    contact = aim - s * direction
    start = contact - params.standoff * direction
    if contact[2] <= params.table_z + params.min_contact_height or start[2] <= params.table_z + params.min_start_height:
        return None
    return TouchCandidate(start=start, direction=direction, expected_contact=contact, score=candidate.score,
                          variance=float(gpis.variance(contact[None, :])[0]), motion_cost=candidate.motion_cost,
                          considered=candidate.considered, considered_scores=candidate.considered_scores)


def _aim_behind_observed_points(gpis: Gpis, points, normals, params: ExplorationConfig) -> np.ndarray:
    """Unit approach directions (C, 3): from each candidate towards the observed point, moved
    `aim_depth` into the object, whose direction is closest to the candidate's -n without
    pointing up by more than `max_upward_direction` (see the module docstring)."""
    targets = aim_points(gpis, params)
    towards = targets[None, :, :] - points[:, None, :]  # (C, M, 3)
    towards /= np.maximum(np.linalg.norm(towards, axis=2), 1e-12)[:, :, None]
    cosine = np.einsum("cmk,ck->cm", towards, -normals)
    cosine = np.where(towards[:, :, 2] <= params.max_upward_direction, cosine, -np.inf)
    best = np.argmax(cosine, axis=1)
    return towards[np.arange(len(points)), best]


def plan_touches(
    gpis: Gpis,
    camera_position,
    n: int,
    params: ExplorationConfig = ExplorationConfig(),
    home_position=None,
    feasible=None,
    targets=None,
    truth: trimesh.Trimesh | None = None,
) -> list[TouchCandidate]:
    """The next `n` touches (0 <= n), chosen greedily by cost-aware information gain.

    Args:
        gpis: the current shape estimate.
        camera_position: p_WC; touches go to the side the camera did not see.
        n: number of touches (0 gives an empty list).
        params: see `ExplorationConfig`.
        home_position: where the fingertip starts; default: `standoff` above
            the top centre of the observed points.
        feasible: optional predicate on a TouchCandidate (e.g. "the arm can make
            this touch"); the best-scoring feasible candidate is taken each time.
        targets: (T, 3) points the rule "grasp_contacts" aims at (the best grasps' finger
            contacts on the estimate); None or empty: the paper's rule.
        truth: the true surface (world frame), which the rule "oracle" alone looks at.

    Returns:
        Up to `n` touches: fewer (none at all on an object too low to touch above
        `min_contact_height` on its unseen side, e.g. a 2 cm flat box) when the
        candidates run out; S3 then goes on with what the camera saw.

    Raises:
        ValueError: n < 0, or the rule "oracle" without `truth`.
    """
    if n < 0:
        raise ValueError(f"number of touches must be >= 0, got {n}")
    if params.rule == "oracle" and truth is None:
        raise ValueError("the touch rule 'oracle' chooses with the true surface: pass plan_touches(truth=...); "
                         "it serves evaluations, where the truth is known")
    if n == 0:
        return []
    points, normals, directions, high = _candidates(gpis, camera_position, params)
    pitching = feasible is not None and bool(params.fallback_pitches_deg)
    if not high.any() and not (pitching and len(points)):
        return []
    observed = gpis.observed_points
    if home_position is None:
        home_position = np.array(
            [*observed[:, :2].mean(axis=0), observed[:, 2].max() + params.standoff]
        )
    reference = np.asarray(home_position, dtype=float).reshape(3)
    starts = points - params.standoff * directions
    noise_var = gpis.config.contact_noise**2

    targets = None if targets is None else np.asarray(targets, float).reshape(-1, 3)
    rule = params.rule if params.rule != "grasp_contacts" or (targets is not None and len(targets)) else "variance"
    # Rule "random": the high candidates' draws as `touch_candidates` alone would give them.
    order = np.empty(len(points))
    draws = np.random.default_rng([int(params.seed), 23])
    order[high], order[~high] = draws.random(int(high.sum())), draws.random(int((~high).sum()))
    # Rule "oracle": where each candidate's touch meets the true object (NaN: it misses).
    true_contacts = true_touch_contacts(truth, starts, directions, params.max_travel) if rule == "oracle" else None

    touches: list[TouchCandidate] = []
    model = gpis
    refused = ~high  # the low ones are for the pitched pass only

    def take(available, aims=None):
        """Greedy choices among `available` until `n` touches: the candidates as they are, or
        with `aims` each pitched from above (module docstring, 5)."""
        nonlocal reference, model
        while len(touches) < n and available.any():
            variance = model.variance(points)
            cost = np.linalg.norm(starts - reference, axis=1)
            if rule == "random":
                gain, weight = order, 0.0
            elif rule == "oracle":
                hits = np.isfinite(true_contacts[:, 0])
                error = np.full(len(points), -np.inf)
                if hits.any():
                    error[hits] = np.abs(model.mean(true_contacts[hits]))
                available &= hits
                if not available.any():
                    break
                gain, weight = error, 0.0
            elif rule == "grasp_contacts":
                gain, weight = target_information(model, points, targets, noise_var, variance), params.motion_cost_weight
            else:
                gain, weight = 0.5 * np.log1p(variance / noise_var), params.motion_cost_weight
            score = np.where(available, gain - weight * cost, -np.inf)
            best = int(np.argmax(score))
            considered, considered_scores = points[available], score[available]
            available[best] = False
            candidate = TouchCandidate(
                start=starts[best].copy(),
                direction=directions[best].copy(),
                expected_contact=points[best].copy(),
                score=float(score[best]),
                variance=float(variance[best]),
                motion_cost=float(cost[best]),
                considered=considered,
                considered_scores=considered_scores,
            )
            if aims is not None:
                candidate = next((touch for touch in (pitched_touch(model, candidate, pitch, aims, params)
                                                      for pitch in params.fallback_pitches_deg)
                                  if touch is not None and feasible(touch)), None)
            elif feasible is not None and not feasible(candidate):
                refused[best], candidate = True, None
            if candidate is None:
                continue
            touches.append(candidate)
            reference = candidate.start
            # The hypothetical contact where the estimate expects it; the oracle knows the true one.
            model = model.add_contact(candidate.expected_contact if rule != "oracle" else true_contacts[best])

    # First the candidates as they are; then, when too few were feasible, the refused ones and
    # the low ones pitched from above: where the paper's touches can be made, they are.
    take(high.copy())
    if len(touches) < n and refused.any() and pitching:
        take(refused, aims=aim_points(gpis, params))
    return touches


def target_information(gpis: Gpis, points, targets, noise_var: float, variance=None) -> np.ndarray:
    """(C,) what a noisy f = 0 contact at each candidate tells of f at the targets, in nats:
    sum over targets of -0.5 log(1 - rho^2), rho^2 = cov(t, c)^2 / (var(t) (var(c) + noise_var)),
    clipped below 1 (the thin-plate kernel is not positive definite far beyond the data)."""
    variance = gpis.variance(points) if variance is None else variance
    target_variance = np.maximum(gpis.variance(targets), 1e-12)
    covariance = gpis.covariance(targets, points)  # (T, C)
    rho2 = covariance ** 2 / (target_variance[:, None] * (variance[None, :] + noise_var))
    return (-0.5 * np.log1p(-np.clip(rho2, 0.0, 1.0 - 1e-9))).sum(axis=0)


def simulate_touch(
    mesh: trimesh.Trimesh, touch: TouchCandidate, max_travel: float | None = None
) -> np.ndarray | None:
    """Where a fingertip moving from `touch.start` along `touch.direction` first meets `mesh`.

    Stands in for the force-triggered touch until the closed-loop controller
    exists. Returns the (3,) contact point, or None when the ray misses, the
    hit is farther than `max_travel` [m], or the start already lies inside a
    watertight `mesh` (the finger would have hit the object on the way there).
    """
    if mesh.is_watertight and mesh.contains(touch.start.reshape(1, 3))[0]:
        return None
    locations, _, _ = mesh.ray.intersects_location(
        touch.start.reshape(1, 3), touch.direction.reshape(1, 3), multiple_hits=True
    )
    if len(locations) == 0:
        return None
    distance = np.linalg.norm(locations - touch.start, axis=1)
    nearest = int(np.argmin(distance))
    if max_travel is not None and distance[nearest] > max_travel:
        return None
    return locations[nearest]


def true_touch_contacts(mesh: trimesh.Trimesh, starts: np.ndarray, directions: np.ndarray,
                        max_travel: float | None = None) -> np.ndarray:
    """(C, 3) `simulate_touch` of C touches at once (from `starts` along unit `directions`): the
    first point each meets `mesh`, NaN where it misses, goes beyond `max_travel` or starts inside."""
    starts, directions = np.asarray(starts, float).reshape(-1, 3), np.asarray(directions, float).reshape(-1, 3)
    contacts = np.full((len(starts), 3), np.nan)
    if len(starts) == 0:
        return contacts
    locations, rays, _ = mesh.ray.intersects_location(starts, directions, multiple_hits=True)
    distance = np.linalg.norm(locations - starts[rays], axis=1)
    order = np.lexsort((distance, rays))  # by ray, nearest first
    first = order[np.r_[True, rays[order][1:] != rays[order][:-1]]] if len(order) else order
    keep = first if max_travel is None else first[distance[first] <= max_travel]
    contacts[rays[keep]] = locations[keep]
    if mesh.is_watertight:
        contacts[mesh.contains(starts)] = np.nan
    return contacts


def touch_contacts(gpis: Gpis, camera_position, n: int, truth: trimesh.Trimesh,
                   params: ExplorationConfig = ExplorationConfig()) -> tuple[list[TouchCandidate], np.ndarray]:
    """S2 against a known true surface: the `n` touches `plan_touches` chooses on `gpis` and the
    (K, 3) contacts where they meet `truth` within `params.max_travel` (K < n for misses)."""
    planned, felt = touch_outcomes(gpis, camera_position, n, truth, params)
    return planned, felt_contacts(felt)


def felt_contacts(felt) -> np.ndarray:
    """The (K, 3) contacts of the touches that met the object, from `touch_outcomes`' per-touch
    contacts (None for a miss)."""
    return np.array([c for c in felt if c is not None]).reshape(-1, 3)


def touch_outcomes(gpis: Gpis, camera_position, n: int, truth: trimesh.Trimesh,
                   params: ExplorationConfig = ExplorationConfig(), targets=None) -> tuple[list[TouchCandidate], list]:
    """`touch_contacts` touch by touch: the planned touches and, for each, its (3,) contact or
    None for a miss. The plan is greedy, so the first k of n touches are the k-touch plan: one
    sequence serves every touch count up to n. `targets`: `plan_touches`'."""
    planned = plan_touches(gpis, camera_position, n, params, targets=targets,
                           truth=truth if params.rule == "oracle" else None)
    return planned, [simulate_touch(truth, t, max_travel=params.max_travel) for t in planned]


def leading_link(hand_points_W: np.ndarray, hand_links, lead_point_W, direction, distance, max_travel: float,
                 touching_link: str, clearance: float = 0.005, step: float = 0.002) -> str | None:
    """Which part of the hand, other than `touching_link`, would meet the estimate first when the
    hand translates along `direction` from where its points are; None when the fingertip leads.

    The touch's contact is recorded where the fingertip is when the wrist force rises, so a touch
    is only as true as the fingertip's lead: a hand tilted towards the object may reach it with a
    neighbouring finger first, push it (or tip a light, tall one over) and record a point in the
    air. Along the line, the fingertip's leading point `lead_point_W` travels until the estimate's
    signed distance `distance` (a callable, > 0 outside) drops to 0, or `max_travel` when it misses;
    every other hand point must keep more than `clearance` (the estimate is that far off, or more)
    from the estimate over that travel.

    Args:
        hand_points_W: (M, 3) points on the hand's collision surfaces at the touch's start.
        hand_links: (M,) the link name of each point.
        lead_point_W: (3,) the fingertip's leading point at the start.
        direction: (3,) the touch direction (normalised here).
        distance: signed distance to the estimate, (K, 3) -> (K,).
        max_travel: how far the touch goes at most [m].
        touching_link: the link that touches (its points may meet the estimate).
    Returns:
        The name of the first other link that comes within `clearance` of the estimate (the one
        at the shortest travel), or None.
    """
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    travels = np.arange(0.0, float(max_travel) + step, step)
    tip = np.asarray(lead_point_W, float).reshape(1, 3) + travels[:, None] * d
    met = np.flatnonzero(np.asarray(distance(tip)) <= 0.0)
    travels = travels[: (met[0] + 1 if len(met) else len(travels))]
    links = np.asarray(hand_links)
    others = np.asarray(hand_points_W, float)[links != touching_link]
    if len(others) == 0:
        return None
    swept = others[None, :, :] + travels[:, None, None] * d  # (K, M, 3)
    close = np.asarray(distance(swept.reshape(-1, 3))).reshape(len(travels), len(others)) <= clearance
    if not close.any():
        return None
    first_step = np.argmax(close.any(axis=1))
    return str(links[links != touching_link][np.flatnonzero(close[first_step])[0]])
