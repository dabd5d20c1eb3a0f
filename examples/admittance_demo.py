"""Push the peg 10 mm into the rigid block top with the admittance controller and with robosuite's
stock OSC position controller; print the forces and plot force and tip height over time (PNG).

Run: ``python examples/admittance_demo.py --out outputs/admittance`` (about 20 s on a 2-core CPU).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import robosuite_peg  # noqa: E402, F401  (registers the task and the controller)

# The push experiment lives with the benchmarks (``benchmarks/controller_experiments.py``, not installed).
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from controller_experiments import CONTROLLERS, block_push  # noqa: E402

LABELS = {"admittance": "ADMITTANCE (this package)", "osc": "OSC_POSITION (robosuite, stock gains)"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--depth-mm", type=float, default=10.0, help="commanded depth into the block top, mm (> 0)")
    parser.add_argument("--hold-s", type=float, default=2.0, help="how long the command is held, s (> 0)")
    parser.add_argument("--out", type=Path, default=Path("outputs/admittance"))
    args = parser.parse_args()
    if not args.depth_mm > 0 or not args.hold_s > 0:
        parser.error(f"--depth-mm={args.depth_mm} and --hold-s={args.hold_s} must both be > 0")
    args.out.mkdir(parents=True, exist_ok=True)
    results = {c: block_push(c, depth_m=args.depth_mm / 1000, hold_s=args.hold_s) for c in CONTROLLERS}

    fig, (ax_f, ax_z) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for c, r in results.items():
        ax_f.plot(r.time_s, -r.ft_z, label=LABELS[c])
        ax_z.plot(r.time_s, r.tip_z_mm, label=f"tip, {c}")
    ax_z.plot(results["admittance"].time_s, results["admittance"].command_z_mm, "k--", label="command")
    adm = results["admittance"]
    ax_f.axhline(adm.stiffness * args.depth_mm / 1000, color="gray", ls=":", label="K x depth")
    ax_f.set_ylabel("contact force (N, -ft_z)")
    ax_f.legend(fontsize=8)
    ax_z.set_ylabel("height above block top (mm)")
    ax_z.set_xlabel("time (s)")
    ax_z.legend(fontsize=8)
    fig.suptitle(f"Pushing {args.depth_mm:g} mm into a rigid block")
    fig.tight_layout()
    png = args.out / "admittance_vs_osc.png"
    fig.savefig(png, dpi=110)

    summary = {}
    print(f"{'controller':<12} {'steady N':>9} {'max ft N':>9} {'max substep N':>14} {'final tip mm':>13}")
    for c, r in results.items():
        row = {"steady_force_n": r.steady_force(), "max_ft_n": float((-r.ft_z).max()),
               "max_substep_force_n": float(r.peak_n.max()), "final_tip_mm": float(r.tip_z_mm[-1])}
        summary[c] = row
        print(f"{c:<12} {row['steady_force_n']:9.2f} {row['max_ft_n']:9.2f} {row['max_substep_force_n']:14.1f} "
              f"{row['final_tip_mm']:13.2f}")
    summary["admittance"]["k_times_depth_n"] = adm.stiffness * args.depth_mm / 1000
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"wrote {png} and {args.out / 'summary.json'}")


if __name__ == "__main__":
    main()
