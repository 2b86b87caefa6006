"""``difftraj solve``: one landing problem with SCvx, cold or from a diffusion warm start.

The command runs in one short process, so ``--warm-start diffusion`` samples the distilled
student in numpy by default (``eps_student.npz``, ``planning.warm_start.numpy_guess``): no torch
import (~1.4 s, more than the cold solve), ``NUMPY_STEPS`` DDIM steps, ranked by defect. A
``--model`` ``.pt`` file (or ``--criterion energy``: the bundled energy model) takes the torch path
(``diffusion_guess``, ``GUESS_STEPS``). Without it the command loads no torch or ROS
(``test/test_lazy_imports.py``).
"""

from difftraj_ros.cli.arguments import add, model_options, scvx_settings, write_json


def register(sub):
    p = sub.add_parser("solve", help="solve one landing problem with SCvx",
                       description="Solve the problem in PROBLEM.json (keys in the README) and print a summary.")
    p.add_argument("problem", help="problem JSON file")
    p.add_argument("--guess", help="initial guess, a K x 17 .npy trajectory (default: straight line)")
    add(p, "out", "write the solution JSON here")
    p.add_argument("--settings", help="SCvx settings YAML (default: built-in, as config/scvx.yaml)")
    p.add_argument("--reference", action="store_true",
                   help="solve for the reference optimum instead: long and tight (trust penalty 0.01, stationarity "
                        "1e-4, up to 300 iterations), restarted twice from its own answer, best feasible run kept")
    p.add_argument("--warm-start", choices=("none", "diffusion"), default="none",
                   help="diffusion: start from the best of --samples conditioned diffusion samples (default none); "
                        "without --model (or with a .npz) the distilled student in numpy, no torch")
    p.add_argument("--samples", type=int, default=8, help="diffusion samples for --warm-start diffusion (default 8)")
    p.add_argument("--criterion", choices=("defect", "energy"), default="defect",
                   help="best-of-N ranking: translational dynamics defect or model energy (default defect)")
    p.add_argument("--steps", type=int, help="DDIM steps per sample (default: warm_start.NUMPY_STEPS for the numpy "
                                             "student, GUESS_STEPS (10) for a .pt --model)")
    model_options(p, "model file: a .npz numpy model (difftraj export-numpy) or a .pt torch model "
                     "(default: the bundled student's .npz)")
    p.set_defaults(func=cmd_solve)


def numpy_path(model, criterion="defect"):
    """Whether the warm start runs the numpy student: ``model`` a ``.npz``, or None with the ``defect``
    criterion (``energy`` needs an energy model: then the bundled teacher, in torch)."""
    from pathlib import Path
    return Path(model).suffix == ".npz" if model is not None else criterion == "defect"


def torch_model(args):
    """Whether ``solve --warm-start diffusion`` samples a torch model (else the numpy student: no torch)."""
    return not numpy_path(args.model, args.criterion)


def diffusion_warm_start(problem, args):
    """``(guess (K, 17), seconds)`` including the model load; fills in ``args.steps``' default."""
    import time

    from difftraj_ros.core.validation import ConfigError
    from difftraj_ros.planning.warm_start import GUESS_STEPS, NUMPY_STEPS
    start = time.perf_counter()
    if torch_model(args):
        from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
        from difftraj_ros.planning.warm_start import diffusion_guess
        args.steps = GUESS_STEPS if args.steps is None else args.steps
        pipeline = TrajectoryPipeline.from_file(args.model, device=args.device)
        guess, _ = diffusion_guess(pipeline, problem, samples=args.samples, criterion=args.criterion, steps=args.steps)
        return guess, time.perf_counter() - start
    from difftraj_ros.diffusion.numpy_student import NumpyStudent
    from difftraj_ros.planning.warm_start import numpy_guess
    if args.criterion != "defect":
        raise ConfigError("--criterion", "the numpy student ranks by defect only (energy needs a .pt energy model)")
    if args.device not in (None, "cpu"):
        raise ConfigError("--device", "the numpy student runs on the CPU; give a .pt --model for another device")
    args.steps = NUMPY_STEPS if args.steps is None else args.steps
    guess, _ = numpy_guess(NumpyStudent.from_file(args.model), problem, samples=args.samples, steps=args.steps)
    return guess, time.perf_counter() - start


def _guess(args, problem):
    """``(guess (K, 17) or None, seconds to make it)``: ``--guess``'s array or the diffusion warm start."""
    import numpy as np

    from difftraj_ros.core import layout as L
    from difftraj_ros.core.validation import ConfigError
    if args.guess:
        guess = np.load(args.guess)
        if guess.shape != (problem.K, L.CHANNELS):
            raise ConfigError(args.guess, f"guess must be a ({problem.K}, {L.CHANNELS}) array, got {guess.shape}")
        return guess, 0.0
    if args.warm_start == "diffusion":
        return diffusion_warm_start(problem, args)
    return None, 0.0


def _solution(args, problem, guess):
    """``(solution, fell_back)``: the reference or the SCvx solve; a warm start that does not converge
    never ends worse than the cold solve: then the cold solve decides."""
    from difftraj_ros.scvx.solver import solve
    if args.reference:
        from difftraj_ros.core.validation import ConfigError
        from difftraj_ros.scvx.reference import reference_solve
        if guess is not None:
            raise ConfigError("--reference", "the reference solve starts cold; give no --guess or --warm-start")
        return reference_solve(problem, settings=scvx_settings(args.settings)), False
    solution = solve(problem, initial_guess=guess, settings=scvx_settings(args.settings))
    if args.warm_start == "diffusion" and not solution.converged:
        warm = solution
        solution = solve(problem, settings=scvx_settings(args.settings))
        print(f"warm-started solve did not converge ({warm.reason}, {warm.iterations} iterations, "
              f"{warm.solve_time_s:.3f} s): solved cold")
        return solution, True
    return solution, False


def cmd_solve(args):
    from difftraj_ros.vehicle.problem import Problem
    problem = Problem.from_json(args.problem)
    guess, guess_time_s = _guess(args, problem)
    solution, fell_back = _solution(args, problem, guess)
    print(summary(problem, solution))
    if args.warm_start == "diffusion":
        model = args.model or ("the numpy student" if not torch_model(args) else "the bundled model")
        print(f"guess         best of {args.samples} diffusion samples of {model} ({args.steps} DDIM steps) by "
              f"{args.criterion}: {guess_time_s:.3f} s")
    if args.out:
        record = {key: value for key, value in solution.to_dict().items() if key != "history"}
        write_json(args.out, {**record, "guess_time_s": guess_time_s, "warm_start_fell_back": fell_back})
        print(f"wrote {args.out}")
    return 0 if solution.converged else 1


def summary(problem, solution):
    """A short human-readable report of one solve."""
    import numpy as np

    from difftraj_ros.core import layout as L
    z = solution.trajectory
    thrust = np.linalg.norm(z[:, L.T], axis=1)
    lines = [
        f"converged     {solution.converged} ({solution.reason}) after {solution.iterations} iterations",
        f"t_f           {solution.t_f:.4f}   fuel {solution.fuel:.4f}   landing at "
        f"({z[-1, 0]:.3f}, {z[-1, 1]:.3f}, {z[-1, 2]:.3f})",
        f"thrust        {thrust.min():.3f} .. {thrust.max():.3f}   (bounds {problem.T_min:.3f} .. {problem.T_max:.3f})",
        f"time          {solution.solve_time_s:.3f} s (discretize {solution.time_discretize_s:.3f} s, "
        f"convex solves {solution.time_solve_s:.3f} s)",
    ]
    if problem.keep_outs:
        lines.append(keep_out_summary(problem, solution))
    return "\n".join(lines)


def keep_out_summary(problem, solution):
    """One line: the least level ``‖H (r − c)‖`` of the nodes over the volumes, and the dense flight's verdict."""
    from difftraj_ros.core import layout as L
    from difftraj_ros.vehicle.feasibility import keep_out_intrusion
    level = min(float(volume.level(solution.trajectory[:, L.R]).min()) for volume in problem.keep_outs)
    depth, time, index = keep_out_intrusion(problem, solution.trajectory, solution.t_f)
    flight = ("outside every volume" if index is None
              else f"enters keep-out {index} at t = {time:.3f} (depth {depth:.3g})")
    return (f"keep-outs     {len(problem.keep_outs)}: least node level {level:.3f} (1 on the surface); "
            f"propagated flight {flight}")
