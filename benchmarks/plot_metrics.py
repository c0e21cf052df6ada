"""Plot a training run's learning curve from its metrics CSV (``OUT.metrics.csv``).

    python benchmarks/plot_metrics.py models/flat.metrics.csv -o docs/flat_curve.png
"""

from __future__ import annotations

import argparse
import csv

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("csv")
    ap.add_argument("-o", "--output", required=True)
    args = ap.parse_args()
    rows = [r for r in csv.DictReader(open(args.csv)) if r.get("charts/reward_per_step")]
    samples = [int(r["samples"]) / 1e6 for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    ax[0].plot(samples, [float(r["charts/reward_per_step"]) for r in rows])
    ax[0].set(xlabel="samples (millions)", ylabel="reward per step", ylim=(0, 1),
              title="training episodes: reward per step")
    ax[1].plot(samples, [float(r["charts/episode_length"]) for r in rows])
    ax[1].set(xlabel="samples (millions)", ylabel="episode length (steps)",
              title="episode length (256 = time limit)")
    for a in ax:
        a.grid(alpha=0.3)
    wall = float(rows[-1]["wall_s"])
    fig.suptitle(f"{args.csv}  ({wall / 60:.1f} min wall-clock)")
    fig.tight_layout()
    fig.savefig(args.output, dpi=100)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
