"""Regenerate the results: run the protocols, write results/*.json, render docs/results.md.

    python experiments/report.py                       # every protocol, then the page
    python experiments/report.py --only compare-flat,robustness [--episodes 5]
    python experiments/report.py --render              # the page from the JSON already there
    python experiments/report.py --only compare-flat --controllers hybrid,hybrid+safety

Protocols (atros_wbc.report.PROTOCOLS): compare-flat, compare-grass, compare-slope,
compare-stairs, stairs-randomized, stairs-neighbours, stairs-geometry, robustness, yaw,
tracking. Each writes results/<protocol>.json (replaced atomically); the page renders every
JSON present. The tracking protocol also draws its heat maps, tracking.png, beside the page
(docs/; beside the JSON for a --results folder elsewhere).
Cards: experiments/evaluate.py POLICY --card.
"""

from __future__ import annotations

import sys
from pathlib import Path

from atros_wbc.cli import ArgumentParser, positive_int
from atros_wbc.report import (
    DOC_PATH,
    PROTOCOLS,
    RESULTS_DIR,
    run_protocol,
    stale_results,
    write_doc,
)


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=None, help="comma-separated protocol names")
    parser.add_argument("--episodes", type=positive_int, default=None, help="override per protocol")
    parser.add_argument(
        "--controllers",
        default=None,
        help="comma-separated: measure only these rows again, keep the others in the JSON",
    )
    parser.add_argument("--render", action="store_true", help="only render the page")
    parser.add_argument("--results", type=Path, default=RESULTS_DIR, help="JSON folder")
    parser.add_argument("--doc", type=Path, default=DOC_PATH, help="the page to write")
    args = parser.parse_args(argv)
    names = list(PROTOCOLS)
    if args.only is not None:
        names = [n.strip() for n in args.only.split(",") if n.strip()]
        unknown = [n for n in names if n not in PROTOCOLS]
        if unknown or not names:
            print(
                f"error: unknown protocol {unknown or args.only!r}; valid: {', '.join(PROTOCOLS)}",
                file=sys.stderr,
            )
            return 2
    controllers = None
    if args.controllers is not None:
        controllers = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    if not args.render:
        for name in names:
            print(f"protocol {name} ...", flush=True)
            try:
                path = run_protocol(name, args.episodes, args.results, controllers)
            except ValueError as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
            print(f"  wrote {path}", flush=True)
    for line in stale_results(args.results):
        print(f"warning: {line}: the page shows it as measured", file=sys.stderr)
    print(f"rendered {write_doc(args.results, args.doc)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
