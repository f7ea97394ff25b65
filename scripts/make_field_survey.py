"""Write a synthetic survey of a GP-prior field as a measurements ``.npz`` (arrays ``x``, ``y``, ``value``,
the format :func:`planner.maps.readers.read_measurements` reads), by :func:`planner.maps.synthetic.synthetic_survey`.

Default: the field scenario's survey, 1 000 000 measurements of a 1 km x 1 km field (sigma_f^2 = 1,
sigma_l = 2 m, noise variance 0.01) along lawnmower lines 2 m apart, seed 0::

    python scripts/make_field_survey.py field-survey.npz

``--truth FILE.npy`` also writes the true field on its lattice (grid[iy, ix], sigma_l / 8 spacing).
Bad arguments: one line on stderr naming the flag, exit 2.
"""

from __future__ import annotations

import sys

import numpy as np

from planner.maps.synthetic import PATTERNS, synthetic_survey
from planner.util.files import atomic_output
from sim.app.cli.args import Parser
from sim.app.cli.errors import UsageError


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="make_field_survey.py", description="Write a synthetic GP-prior survey (.npz).")
    ap.add_argument("output", help="the .npz file to write")
    ap.add_argument("--n", type=int, default=1_000_000, help="measurements (default 1 000 000)")
    ap.add_argument("--size", type=float, default=1000.0, help="side of the square field, m (default 1000)")
    ap.add_argument("--sigma-f2", type=float, default=1.0, help="signal variance (default 1)")
    ap.add_argument("--length-scale2", type=float, default=4.0, help="squared length scale, m^2 (default 4)")
    ap.add_argument("--noise-var", type=float, default=0.01, help="measurement noise variance (default 0.01)")
    ap.add_argument("--level", type=float, default=0.0, help="the field's mean (default 0)")
    ap.add_argument("--pattern", choices=PATTERNS, default="lawnmower", help="sites (default lawnmower)")
    ap.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    ap.add_argument("--truth", default=None, help="also write the true field (.npy)")
    try:
        args = ap.parse_args(argv)
        if not args.output.endswith(".npz"):
            raise UsageError(f"output: expected a .npz file name, got {args.output!r}")
        half = args.size / 2
        flags = {"n": "--n", "extent": "--size", "sigma_f2": "--sigma-f2", "length_scale2": "--length-scale2"}
        flags.update(noise_var="--noise-var", level="--level")
        try:
            survey = synthetic_survey(
                args.n,
                (-half, half, -half, half),
                args.sigma_f2,
                args.length_scale2,
                args.noise_var,
                np.random.default_rng(args.seed),
                level=args.level,
                pattern=args.pattern,
            )
        except ValueError as exc:
            name, _, rest = str(exc).partition(": ")
            raise UsageError(f"{flags.get(name, name)}: {rest}") from None
    except UsageError as exc:
        print(f"make_field_survey.py: {exc}", file=sys.stderr)
        return 2
    try:
        with atomic_output(args.output) as out, open(out.tmp, "wb") as fh:
            np.savez(fh, x=survey.points[:, 0], y=survey.points[:, 1], value=survey.values)
        if args.truth:
            with atomic_output(args.truth) as out, open(out.tmp, "wb") as fh:
                np.save(fh, survey.field)
    except OSError as exc:
        print(f"make_field_survey.py: {exc}", file=sys.stderr)
        return 2
    print(f"{args.output}: {args.n} measurements over {args.size:g} x {args.size:g} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
