"""A training's loss history: ``history.jsonl`` (one JSON line of losses per step, each with its
phase) and ``losses.png`` (their curves)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

HISTORY, PLOT = "history.jsonl", "losses.png"
LOG_TERMS = ("total", "recon", "video", "affordance", "depth", "action")


def read_history(out: Path) -> list[dict]:
    """The step records of ``out/history.jsonl`` (none when it does not exist)."""
    path = out / HISTORY
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []


def write_history(out: Path, history: list[dict]) -> None:
    """Replace ``out/history.jsonl`` with ``history`` (atomically)."""
    tmp = out / (HISTORY + ".tmp")
    tmp.write_text("".join(json.dumps(r) + "\n" for r in history))
    tmp.replace(out / HISTORY)


def plot_history(history: list[dict], path: Path) -> Path | None:
    """Loss curves (one panel per phase, log scale, raw and smoothed) as a PNG; None without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    phases = list(dict.fromkeys(str(r.get("phase", "")) for r in history))
    if not phases:
        return None
    fig, axes = plt.subplots(1, len(phases), figsize=(5 * len(phases), 3.6), squeeze=False)
    for ax, phase in zip(axes[0], phases):
        rows = [r for r in history if str(r.get("phase", "")) == phase]
        steps = np.array([r["step"] for r in rows])
        for key in LOG_TERMS:
            if key not in rows[0]:
                continue
            y = np.array([r.get(key, np.nan) for r in rows], dtype=float)
            k = max(1, len(y) // 20)
            smooth = np.convolve(y, np.ones(k) / k, mode="valid")
            line, = ax.plot(steps[k - 1:], smooth, label=key)
            ax.plot(steps, y, color=line.get_color(), alpha=0.2, linewidth=0.8)
        ax.set_yscale("log")
        ax.set_xlabel("step")
        ax.set_title(f"phase {phase}")
        ax.legend(fontsize=7)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)
    return path
