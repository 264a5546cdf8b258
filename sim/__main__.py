"""fbm-sim: simulate one realization of the variable-range fiber bundle and summarise it."""
import argparse
import json
import os
import sys


def _parser():
    p = argparse.ArgumentParser(
        prog="fbm-sim",
        description="Load one L x L variable-range fiber bundle (K(r) = r^-gamma, Weibull or "
                    "uniform thresholds) quasi-statically to global failure and summarise it.")
    p.add_argument("--L", type=int, required=True, help="linear size (N = L*L fibers)")
    p.add_argument("--gamma", type=float, required=True, help="load-transfer exponent >= 0")
    p.add_argument("--distribution", choices=("weibull", "uniform"), default="weibull",
                   help="threshold distribution (default weibull)")
    p.add_argument("--rho", type=float, default=None, help="Weibull shape (default 2)")
    p.add_argument("--sigma0", type=float, default=None, help="Weibull scale (default 1)")
    p.add_argument("--low", type=float, default=None,
                   help="uniform thresholds: lower end (default 0)")
    p.add_argument("--high", type=float, default=None,
                   help="uniform thresholds: upper end, excluded (default 1)")
    p.add_argument("--seed", type=int, default=None,
                   help="threshold seed; the same seed gives the same realization bit for bit")
    p.add_argument("--method", choices=("auto", "direct", "fast"), default="auto",
                   help="algorithm: the O(N^2) direct method, the sub-quadratic fast one, or "
                        "auto (the faster for this L; default)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object with the scalars and the arrays")
    return p


def _as_json(real):
    out = real.summary()
    out.update(
        avalanche_sizes=real.avalanche_sizes.tolist(),
        avalanche_lifetimes=real.avalanche_lifetimes.tolist(),
        avalanche_stress=real.avalanche_stress.tolist(),
        cluster_sizes=real.cluster_sizes.tolist(),
        broken=[row.astype(int).tolist() for row in real.broken],
    )
    return json.dumps(out)


def _as_text(real):
    s = real.summary()
    seed = "none (fresh entropy)" if s["seed"] is None else s["seed"]
    return "\n".join([
        f"fiber bundle L = {s['L']} (N = {s['N']}), gamma = {s['gamma']:g}, "
        f"{real.disorder.describe()}, seed = {seed}",
        f"  sigma_c                {s['sigma_c']:.10g}",
        f"  broken fraction        {s['broken_fraction']:.6f}   (just before failure)",
        f"  avalanches             {s['n_avalanches']}   (largest {s['largest_avalanche']}; "
        f"catastrophic {s['final_avalanche_size']})",
        f"  clusters m0            {s['m0']}",
        f"  broken fibers m1       {s['m1']}",
        f"  mean cluster m2/m1     {s['m2_over_m1']:.4f}   (largest {s['largest_cluster']})",
        f"  wall time              {s['wall_time']:.3f} s   ({s['method']} method)",
    ])


def main(argv=None):
    """Entry point of ``fbm-sim`` and ``python -m sim``; returns the exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
    own = {"weibull": ("rho", "sigma0"), "uniform": ("low", "high")}[args.distribution]
    for key in ("rho", "sigma0", "low", "high"):
        if getattr(args, key) is not None and key not in own:
            parser.error(f"--{key} is a parameter of the "
                         f"{'uniform' if key in ('low', 'high') else 'weibull'} distribution, "
                         f"not of --distribution {args.distribution}")
    params = {key: getattr(args, key) for key in own if getattr(args, key) is not None}
    from . import simulate  # after parsing, so --help does not import numba
    try:
        real = simulate(args.L, args.gamma, seed=args.seed, method=args.method,
                        distribution=args.distribution, **params)
    except ValueError as exc:
        print(f"fbm-sim: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"fbm-sim: error: not enough memory for L = {args.L} (N = {args.L ** 2} fibers; "
              "the direct method's kernel table alone takes 16 N bytes)", file=sys.stderr)
        return 2
    try:
        print(_as_json(real) if args.json else _as_text(real))
        sys.stdout.flush()
    except BrokenPipeError:          # `fbm-sim ... | head -1`: leave quietly, as Unix tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    return 0


if __name__ == "__main__":
    sys.exit(main())
