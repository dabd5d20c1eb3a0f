"""What the touch search buys a policy: the same evaluation episodes with and without it, paired (issue 29).

Run (docs/harder-worlds.md, ninth session)::

    python benchmarks/search_gain.py --pair seed-0 RUN0/eval/main/random/episodes.json SEARCH0/random/episodes.json \
        [--pair seed-1 ...] [--out search_gain.json]

Each ``--pair NAME PLAIN SEARCH`` names two ``episodes.json`` of one policy (``robosuite-peg evaluate``, same
``--seed``, scenario and episodes), the second made with ``--search``. The script checks that the episodes are the
same (their seeds), then prints per pair the success rate of each with its Wilson interval, the searched share and
where the failures end, and over all pairs the seed-mean of each with its bootstrap interval and the paired
difference (search minus plain; two-level bootstrap interval, exact McNemar p).
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

from robosuite_peg.rl.stats import paired_comparison, seed_mean_ci, wilson_interval


def _records(path: str) -> list[dict]:
    data = json.loads(Path(path).read_text())
    return data["records"]


def compare(pairs: list[tuple[str, str, str]]) -> dict:
    plain_all, search_all, rows = {}, {}, {}
    for name, plain_path, search_path in pairs:
        plain, search = _records(plain_path), _records(search_path)
        if [r["seed"] for r in plain] != [r["seed"] for r in search]:
            raise ValueError(f"{name}: {plain_path} and {search_path} hold different episodes (their seeds differ); "
                             "evaluate both with the same --seed, scenario and --episodes")
        a = [int(r["success"]) for r in search]
        b = [int(r["success"]) for r in plain]
        search_all[name], plain_all[name] = a, b
        rows[name] = {
            "episodes": len(a),
            "plain": {"success_rate": sum(b) / len(b), "wilson95": wilson_interval(sum(b), len(b))},
            "search": {"success_rate": sum(a) / len(a), "wilson95": wilson_interval(sum(a), len(a)),
                       "searched": sum(bool(r.get("searched")) for r in search) / len(search),
                       "failures": dict(Counter(r["outcome"] for r in search if not r["success"]))},
        }
    out = {"pairs": rows, "plain": seed_mean_ci(plain_all), "search": seed_mean_ci(search_all),
           "search_minus_plain": paired_comparison(search_all, plain_all)}
    return json.loads(json.dumps(out))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pair", nargs=3, action="append", required=True, metavar=("NAME", "PLAIN", "SEARCH"))
    p.add_argument("--out", default=None, help="write the figures as JSON here")
    args = p.parse_args(argv)
    result = compare([tuple(x) for x in args.pair])
    for name, row in result["pairs"].items():
        pl, se = row["plain"], row["search"]
        print(f"{name}: plain {pl['success_rate']:.0%} {[round(v, 2) for v in pl['wilson95']]}  "
              f"search {se['success_rate']:.0%} {[round(v, 2) for v in se['wilson95']]}  "
              f"(searched {se['searched']:.0%}; failures {se['failures']})")
    d = result["search_minus_plain"]
    print(f"seed mean: plain {result['plain']['mean']:.1%} {result['plain']['ci95']}  "
          f"search {result['search']['mean']:.1%} {result['search']['ci95']}")
    print(f"search - plain: {d['diff']:+.1%} {d['ci95']} (McNemar p = {d['p_value']:.2g}; "
          f"search only {d['a_only']}, plain only {d['b_only']}, pairs {d['pairs']})")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
