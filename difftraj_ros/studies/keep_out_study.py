"""``difftraj evaluate keep-outs``: SCvx around one volume from a straight line, from three starts, and
from composed diffusion samples (zero-shot).

The requests (issue 33): Table 2 states (thrust-to-weight at least :data:`CAPABLE_THRUST_TO_WEIGHT`),
each first solved with its landing site free (the default box); one volume of radius ``R`` in
:data:`RADIUS` on the ground (center ``z = 0``) is centered on the horizontal path from the start to that
free-site optimum's touchdown at a share :data:`FRACTION` of the way, moved sideways by up to
:data:`SIDEWAYS` ``R``; the request lands at that touchdown with the volume as its keep-out. A volume
within :data:`START_CLEARANCE` ``R`` of the start or :data:`SITE_CLEARANCE` ``R`` of the touchdown
(horizontally) is drawn again, up to :data:`REDRAWS` times. Shapes (:data:`SHAPES`): ``dome`` (a
half-sphere, the issue's; descents from Table 2's altitudes of 1–4 mostly pass above it), ``hill`` (the
dome stretched up to ``R`` above the straight line at its center: the line crosses it, a descent may pass
over it) and ``tower`` (stretched to twice the start's altitude: a descent passes it left or right).

Methods: SCvx from the straight line; the best of three starts, the straight line and the line bent left
and right (:func:`~difftraj_ros.scvx.detours.detour_guess`), the accepted solve of least ``t_f`` at the
three solves' time; with a model, ``composed``: :data:`SAMPLES` boundary-inpainted samples of the model
with x̂₀ projected out of the volume at every step (:mod:`~difftraj_ros.composition.keep_out_projection`, the model
not retrained), the best by dynamics defect refined by SCvx, at the sampling and solve time; ``plain``:
the same without the projection (the control); ``mean``: the composed samples replaced by copies of their
mean, refined (the control of the class choice: the mean of samples on both sides of a volume lies inside
it). A request is *two-sided* when its composed samples pass it in two classes or more. A solve is
accepted when it converged, passes the node checks and the touchdown propagation
(:func:`~difftraj_ros.scvx.reference.feasible`) and its densely propagated flight enters no volume
(:func:`~difftraj_ros.vehicle.feasibility.keep_out_intrusion`). A request is *active* when its optimum
without the volume (SCvx from the straight line) flies through it.
"""

import time

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.scvx.detours import CLASSES, SIDES, detour_guess, lateral_direction, passage_class
from difftraj_ros.scvx.reference import CONSTRAINT_TOLERANCE, feasible
from difftraj_ros.scvx.solver import solve
from difftraj_ros.vehicle.distribution import problem_rng
from difftraj_ros.vehicle.feasibility import keep_out_intrusion
from difftraj_ros.vehicle.problem import KeepOut

CAPABLE_THRUST_TO_WEIGHT = 1.5
RADIUS = (0.5, 1.0)
FRACTION = (0.3, 0.7)
SIDEWAYS = 0.3
REDRAWS = 20
STARTS = ("straight", *SIDES)
SHAPES = ("dome", "hill", "tower")
START_CLEARANCE = 2.0   # radii: a start next to a volume with its initial velocity towards it cannot avoid it
SITE_CLEARANCE = 1.25   # radii: a site at a tower's foot, reached at 0.1 downwards, leaves no way in
SAMPLES = 16            # diffusion samples per request (the planner's candidates)
SAMPLE_STEPS = 10       # DDIM steps by default (planning.warm_start.GUESS_STEPS)
PROJECTION_MARGIN = 0.05
METHODS = ("straight", "best_of_three", "composed", "mean", "plain")


def accepted(problem, solution):
    """Whether ``solution`` passes the checks of this module's docstring; ``(accepted, reason)``."""
    if not feasible(problem, solution):
        return False, solution.reason if not solution.converged else "fails the node or propagation checks"
    depth, when, index = keep_out_intrusion(problem, solution.trajectory, solution.t_f)
    if depth > CONSTRAINT_TOLERANCE:
        return False, f"the propagated flight enters keep-out {index} at t = {when:.3g} (depth {depth:.3g})"
    return True, "accepted"


def draw_dome(problem, touchdown, rng, shape="dome"):
    """A :class:`KeepOut` of ``shape`` (:data:`SHAPES`) between ``problem``'s start and ``touchdown (2,)``
    outside which both lie, or None."""
    start = np.asarray(problem.r0[:2])
    path = np.append(touchdown - start, 0.0)
    left = lateral_direction(problem, np.vstack([problem.r0, [*touchdown, 0.0]]))
    for _ in range(REDRAWS):
        radius, share = rng.uniform(*RADIUS), rng.uniform(*FRACTION)
        center = np.append(start, 0.0) + share * path + rng.uniform(-SIDEWAYS, SIDEWAYS) * radius * left
        height = {"dome": radius, "hill": radius + (1.0 - share) * problem.r0[2], "tower": 2.0 * problem.r0[2]}[shape]
        dome = KeepOut(tuple(center), (radius, radius, height))
        clear = (np.linalg.norm(start - center[:2]) >= START_CLEARANCE * radius
                 and np.linalg.norm(touchdown - center[:2]) >= SITE_CLEARANCE * radius)
        if clear:
            return dome
    return None


def keep_out_requests(n, seed, distribution, settings, shape="dome"):
    """``n`` requests of the module docstring from stream ``seed``: a list of Problems."""
    requests, index = [], 0
    while len(requests) < n:
        rng = problem_rng(seed, index)
        index += 1
        problem = distribution.sample(rng)
        if problem.thrust_to_weight < CAPABLE_THRUST_TO_WEIGHT:
            continue
        free = solve(problem.replace(landing_site=None), settings=settings)
        if not free.converged:
            continue
        touchdown = free.trajectory[-1, L.R_XY]
        dome = draw_dome(problem, touchdown, rng, shape)
        if dome is not None:
            requests.append(problem.replace(landing_site=tuple(touchdown), keep_outs=(dome,)))
    return requests


def _run(problem, solution, start, time_s):
    """One row of a method's solve: its verdict, t_f, iterations, time and the class it passed."""
    ok, reason = accepted(problem, solution)
    return {"start": start, "accepted": ok, "reason": reason, "t_f": solution.t_f if ok else None,
            "iterations": solution.iterations, "time_s": time_s, "positions": solution.trajectory[:, L.R].tolist(),
            "class": passage_class(problem, problem.keep_outs[0], solution.trajectory, solution.t_f) if ok else None}


def solve_from(problem, start, settings):
    """SCvx on ``problem`` from ``start`` (one of :data:`STARTS`): a row of :func:`_run`."""
    guess, t_f = (None, None) if start == "straight" else detour_guess(problem, problem.keep_outs[0], start)
    solution = solve(problem, initial_guess=guess, t_f_guess=t_f, settings=settings)
    return _run(problem, solution, start, solution.solve_time_s)


def scvx_methods(problem, settings):
    """``(runs, methods)``: the solve of each of :data:`STARTS` (:func:`solve_from`) and the ``straight`` and
    ``best_of_three`` methods (the accepted start of least t_f, at the three solves' time)."""
    runs = {start: solve_from(problem, start, settings) for start in STARTS}
    good = [run for run in runs.values() if run["accepted"]]
    best = dict(min(good, key=lambda run: run["t_f"])) if good else dict(runs["straight"], accepted=False, t_f=None)
    best["time_s"] = sum(run["time_s"] for run in runs.values())
    return runs, {"straight": runs["straight"], "best_of_three": best}


def sampled(pipeline, problem, settings, project, seed, steps=SAMPLE_STEPS):
    """The composed (``project``) or plain diffusion method on ``problem``: a row of :func:`_run` plus the
    classes of the samples (``sample_classes``); with ``project`` also the ``mean`` control, the same samples
    replaced by copies of their mean: ``{method: row}``."""
    from difftraj_ros.composition.composed import ComposedSampler
    from difftraj_ros.composition.keep_out_projection import KeepOutProjection
    from difftraj_ros.planning.inpainting import problem_inpainting
    from difftraj_ros.planning.sampling import ensemble_mean
    from difftraj_ros.planning.warm_start import problem_condition, rank_samples
    begin = time.perf_counter()
    projection = KeepOutProjection(pipeline, problem.keep_outs, PROJECTION_MARGIN) if project else None
    sampler = ComposedSampler(pipeline, inpainting=problem_inpainting(problem, pipeline.horizon, site=True),
                              projection=projection)
    batch = sampler.sample(SAMPLES, steps=steps, seed=seed, condition=problem_condition(pipeline, problem))
    best = batch[rank_samples(pipeline, batch, "defect", gravity=problem.g)[0]]
    sampling_s = time.perf_counter() - begin
    name = "composed" if project else "plain"
    rows = {name: _refined(problem, batch, best, settings, sampling_s, name)}
    if project:
        mean = ensemble_mean(batch)
        rows["mean"] = _refined(problem, np.repeat(mean[None], len(batch), axis=0), mean, settings, sampling_s,
                                "mean")
    return rows


def _refined(problem, batch, guess, settings, sampling_s, name):
    """The row of the SCvx solve from ``guess (K, 17)`` chosen among ``batch (N, K, 17)``, with the batch's classes."""
    solution = solve(problem, initial_guess=guess, settings=settings)
    row = _run(problem, solution, name, sampling_s + solution.solve_time_s)
    volume = problem.keep_outs[0]
    row.update(sampling_s=sampling_s,
               sample_classes={c: sum(passage_class(problem, volume, z) == c for z in batch) for c in CLASSES},
               samples_inside=int(sum(volume.level(z[:, L.R]).min() < 1.0 for z in batch)),
               sample_positions=batch[:, :, L.R].tolist())
    return row


def evaluate_request(problem, settings, pipeline=None, seed=0, steps=SAMPLE_STEPS):
    """One request's row: each method's run (:data:`METHODS`; the diffusion ones with ``pipeline``)."""
    runs, methods = scvx_methods(problem, settings)
    good = [run for run in runs.values() if run["accepted"]]
    if pipeline is not None:
        methods.update(sampled(pipeline, problem, settings, True, seed, steps))
        methods.update(sampled(pipeline, problem, settings, False, seed, steps))
    unconstrained = solve(problem.replace(keep_outs=()), settings=settings)
    return {"volume": problem.keep_outs[0].to_dict(), "landing_site": list(problem.landing_site), "starts": runs,
            "methods": methods, "classes": sorted({run["class"] for run in good}),
            "active": keep_out_intrusion(problem, unconstrained.trajectory, unconstrained.t_f)[0] > 0}


def evaluate_keep_outs(n, seed, distribution, settings, shape="dome", pipeline=None, steps=SAMPLE_STEPS):
    """The study of the module docstring on ``n`` requests of stream ``seed``; see :func:`format_report`."""
    started = time.perf_counter()
    rows = [evaluate_request(problem, settings, pipeline, seed + i, steps)
            for i, problem in enumerate(keep_out_requests(n, seed, distribution, settings, shape))]
    return {"n": n, "seed": seed, "shape": shape, "steps": steps, "rows": rows, "wall_s": time.perf_counter() - started}
