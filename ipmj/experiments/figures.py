"""The reproduction's figures: response plots like the paper's Figs. 7-12 and 17-22, grouped
bar charts like its summary Figs. 13-16 and 23-26, and beyond the paper the swing-up's run.

Each figure is made from a small JSON-friendly *spec* (built in the parent from the runs'
decimated trajectories and indices) by ``make_figure``, which runs in the worker processes:
matplotlib's Agg backend, modest dpi, one file per spec, written whole (``ipmj.files``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from ipmj.files import atomic_path

__all__ = ["make_figure", "response_spec", "summary_spec", "swingup_spec", "time_span", "COLORS", "DPI",
           "SPAN_FACTOR"]

DPI = 90
#: One colour per controller, the same in every figure.
COLORS = {"hybrid": "tab:blue", "lqr": "tab:orange", "pid": "tab:green", "lqr (design)": "tab:purple"}
#: The colour of a plug-in controller's line (``ipmj.experiments.plugin_rows``).
PLUGIN_COLOR = "tab:red"
LABELS = {"hybrid": "hybrid", "lqr": "LQR", "pid": "PID", "lqr (design)": "LQR (paper's design)"}
#: The time axis shows the transient: up to this many times the slowest settling time among
#: the runs that settled (never less than ``MIN_SPAN`` s, never more than the horizon).
SPAN_FACTOR = 2.0
MIN_SPAN = 0.5
#: Measured signal -> (trajectory key, axis label).
SIGNALS = {
    "cart position": ("x", "cart position x (m)"),
    "cart velocity": ("x_dot", "cart velocity dx/dt (m/s)"),
    "pendulum angle": ("theta", "pendulum angle theta (rad)"),
}
GAIN_TITLES = {"paper": "paper's gains", "tuned": "tuned gains"}


def response_spec(tdef: Any, configuration: str, panels: dict[str, dict[str, Any]], path: str,
                  seed_note: str = "", horizon: float = 1.0, bound: dict[str, Any] | None = None) -> dict[str, Any]:
    """Spec of a response figure of ``tdef``: one panel per gain set.

    ``panels``: gains -> controller -> ``{"trajectory": {...} | None, "status_text": str,
    "settling_time": float | None}``. ``bound``: the time-optimal trajectory (``t``, ``y``,
    ``force``, ``settling_time``: ``ipmj.experiments.physical_limit.bound_trajectory``), drawn in
    the tuned panel and, with its force profile, in a panel of its own.
    """
    return {
        "kind": "response", "path": path, "table": tdef.id, "title": tdef.title,
        "measure": tdef.measure, "reference": tdef.reference, "configuration": configuration,
        "paper_figure": tdef.paper_figure, "panels": panels, "seed_note": seed_note, "horizon": horizon,
        "bound": bound,
    }


def summary_spec(name: str, title: str, paper_figures: str, groups: list[dict[str, Any]], path: str) -> dict[str, Any]:
    """Spec of a summary bar chart. ``groups``: one per table (condition), each
    ``{"label", "values": {source: {controller: {"settling_time", "overshoot_pct", "text"}}}}``
    with sources ``paper`` (reported), ``tuned`` and ``paper_gains`` (ours)."""
    return {"kind": "summary", "name": name, "path": path, "title": title,
            "paper_figures": paper_figures, "groups": groups}


def swingup_spec(path: str, trajectory: dict[str, Any], *, title: str, swingup_time: float | None,
                 track: float, force_limit: float, angle_band: float, mode: str = "energy_mode") -> dict[str, Any]:
    """Spec of the swing-up figure: angle (rad), cart position (m), force (N) and the pendulum's
    energy error (J) of one run against time (s), each switch of its ``mode`` signal marked.

    ``trajectory``: the run's decimated trajectory (``ipmj.experiments.runner.Job``: ``t``,
    ``theta``, ``x``, ``force_applied``, ``pendulum_energy_error``, and ``events[mode]``: the
    switches at full rate, 1 a catch, 0 a release). ``swingup_time`` s (None: not swung up);
    ``track`` the track's half-travel (m), ``force_limit`` N and ``angle_band`` rad, drawn as
    limits."""
    return {"kind": "swingup", "path": path, "trajectory": trajectory, "title": title,
            "swingup_time": swingup_time, "track": track, "force_limit": force_limit,
            "angle_band": angle_band, "mode": mode}


def time_span(runs: dict[str, dict[str, Any]], horizon: float) -> float:
    """The end of a panel's time axis, s: ``SPAN_FACTOR`` times the slowest settling time among
    the runs that settled, at least ``MIN_SPAN`` and at most ``horizon``; ``horizon`` where
    none settled (then the whole run is the story)."""
    settled = [r["settling_time"] for r in runs.values()
               if r.get("settling_time") is not None and math.isfinite(r["settling_time"])]
    if not settled:
        return horizon
    return min(horizon, max(MIN_SPAN, SPAN_FACTOR * max(settled)))


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _response(spec: dict[str, Any], path: Path) -> None:
    plt = _plt()
    key, ylabel = SIGNALS[spec["measure"]]
    panels = spec["panels"]
    bound = spec.get("bound")
    fig, axes = plt.subplots(1, len(panels) + (1 if bound else 0), figsize=(5.2 * (len(panels) + bool(bound)), 3.8),
                             squeeze=False)
    # Fixed margins: a layout engine would draw the figure twice.
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.13, top=0.86, wspace=0.25)
    for ax, (gains, runs) in zip(axes[0], panels.items()):
        t_max = 0.0
        for c, r in runs.items():
            tr = r.get("trajectory")
            label = f"{LABELS.get(c, c)}"
            if r.get("settling_time") is not None:
                label += f" (Ts {r['settling_time']:.2f} s)"
            elif r["status_text"] != "completed":
                label += f" ({r['status_text']})"
            else:
                label += " (not settled)"
            if not tr:
                ax.plot([], [], color=COLORS.get(c, PLUGIN_COLOR), label=label)
                continue
            ax.plot(tr["t"], tr[key], color=COLORS.get(c, PLUGIN_COLOR), lw=1.3, label=label)
            t_max = max(t_max, tr["t"][-1])
            if r["status_text"] not in ("completed",):
                ax.plot(tr["t"][-1], tr[key][-1], "x", color=COLORS.get(c, PLUGIN_COLOR), ms=8)
        ref = spec["reference"]
        if ref["kind"] == "step":
            horizon = max(t_max, spec.get("horizon", 1.0))
            ax.step([0, ref.get("start_s", 0.0), horizon], [0, ref["value"], ref["value"]], where="post",
                    color="k", ls="--", lw=1, label=f"reference ({ref['value']:g} {ref['unit']})")
        else:
            ax.axhline(0.0, color="k", ls="--", lw=1, label="reference (0 rad)")
        if not any(r.get("trajectory") for r in runs.values()):
            reasons = sorted({r["status_text"] for r in runs.values()})
            ax.text(0.5, 0.3, "\n".join(reasons), transform=ax.transAxes, ha="center", va="center", color="0.3",
                    bbox={"facecolor": "white", "edgecolor": "0.7"})
        full = max(t_max, spec.get("horizon", 1.0))
        span = time_span(runs, full)
        ax.set_xlim(0, span)
        if span < full:
            ax.text(0.99, 0.01, f"first {span:.2g} s of {full:g} s (twice the slowest settling)",
                    transform=ax.transAxes, ha="right", va="bottom", fontsize=6, color="0.4")
        if bound and gains == "tuned":
            ax.plot(bound["t"], bound["y"], color="k", ls=":", lw=1.2,
                    label=f"time-optimal (Ts {bound['settling_time']:.3f} s)")
        ax.set_title(GAIN_TITLES.get(gains, gains))
        ax.set_xlabel("time t (s)")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    if bound:
        _bound_panel(axes[0][-1], bound, ylabel)
    fig.suptitle(f"Table {spec['table']} ({spec['paper_figure']} of the paper): {spec['title']}; "
                 f"{spec['configuration']} configuration{spec['seed_note']}", fontsize=9)
    fig.savefig(path, dpi=DPI, format="png")  # the temporary name says nothing of the format
    plt.close(fig)


def _bound_panel(ax: Any, bound: dict[str, Any], ylabel: str) -> None:
    """The time-optimal trajectory's force profile (N) and its output, on a twin axis."""
    ax.step(bound["t"], bound["force"], where="post", color="tab:red", lw=1.0, label="force (N)")
    ax.set_ylabel("force (N)", color="tab:red")
    ax.set_xlabel("time t (s)")
    ax.axvline(bound["settling_time"], color="0.4", ls="--", lw=0.8)
    ax.set_xlim(0, min(bound["t"][-1], max(0.05, 2.5 * bound["settling_time"])))
    twin = ax.twinx()
    twin.plot(bound["t"], bound["y"], color="k", lw=1.2)
    twin.set_ylabel(ylabel)
    ax.set_title(f"time-optimal under the limit: settles in {bound['settling_time']:.3f} s")
    ax.grid(True, alpha=0.3)


def _wrapped(t: list[float], theta: list[float]) -> tuple[Any, Any]:
    """``theta`` wrapped to (-pi, pi], its line broken where it wraps (no vertical stroke)."""
    import numpy as np

    tt, th = np.asarray(t, dtype=float), np.asarray(theta, dtype=float)
    th = np.mod(th + np.pi, 2 * np.pi) - np.pi
    jumps = np.flatnonzero(np.abs(np.diff(th)) > np.pi) + 1
    return np.insert(tt, jumps, np.nan), np.insert(th, jumps, np.nan)


def _swingup(spec: dict[str, Any], path: Path) -> None:
    plt = _plt()
    tr = spec["trajectory"]
    t = tr["t"]
    switches = (tr.get("events") or {}).get(spec["mode"], [])
    ts = spec["swingup_time"]
    fig, axes = plt.subplots(4, 1, figsize=(8.0, 8.2), sharex=True)
    fig.subplots_adjust(left=0.11, right=0.97, bottom=0.07, top=0.93, hspace=0.12)
    panels = (
        ("theta", "angle theta (rad)", ((spec["angle_band"], "upright band"),)),
        ("x", "cart position x (m)", ((spec["track"], "track limit"),)),
        ("force_applied", "force on the cart (N)", ((spec["force_limit"], "force limit"),)),
        ("pendulum_energy_error", "E - E_up (J)", ()),
    )
    for ax, (key, label, limits) in zip(axes, panels):
        if key == "theta":
            ax.plot(*_wrapped(t, tr[key]), color="tab:blue", lw=1.2)
        elif key in tr:
            ax.plot(t, tr[key], color="tab:blue", lw=1.0)
        for value, what in limits:
            for sign in (1, -1):
                ax.axhline(sign * value, color="0.5", ls=":", lw=0.9, label=what if sign == 1 else None)
        if key == "pendulum_energy_error":
            ax.axhline(0.0, color="0.5", ls=":", lw=0.9, label="upright at rest")
        named: set[str] = set()
        for when, value in switches:
            caught = value == 1.0
            what = "catch (pump -> catch)" if caught else "release (catch -> pump)"
            ax.axvline(when, color="tab:green" if caught else "tab:red", ls="-" if caught else "--", lw=1.0,
                       label=None if what in named else what)
            named.add(what)
        if ts is not None:
            ax.axvline(ts, color="k", ls="-.", lw=1.0, label=f"swung up ({ts:.3f} s)")
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, alpha=0.3)
    for ax in axes:
        ax.legend(fontsize=6, loc="upper right" if ax is not axes[-1] else "lower right", ncol=2)
    axes[-1].set_xlabel("time t (s)")
    full = t[-1] if t else 1.0
    axes[-1].set_xlim(0, full if ts is None else min(full, max(3.0, 2.0 * ts)))
    catches = sum(1 for _, v in switches if v == 1.0)
    fig.suptitle(f"{spec['title']}: {catches} catch{'es' if catches != 1 else ''}, "
                 f"{len(switches) - catches} release{'s' if len(switches) - catches != 1 else ''}"
                 + (f"; swung up at {ts:.3f} s" if ts is not None else "; not swung up"), fontsize=9)
    fig.savefig(path, dpi=DPI, format="png")  # the temporary name says nothing of the format
    plt.close(fig)


_SOURCES = (("paper", "paper (reported)"), ("tuned", "ours, tuned gains"), ("paper_gains", "ours, paper's gains"))
_INDICES = (("settling_time", "settling time (s)"), ("overshoot_pct", "overshoot (%)"))


def _summary(spec: dict[str, Any], path: Path) -> None:
    plt = _plt()
    groups = spec["groups"]
    controllers = list(COLORS)
    fig, axes = plt.subplots(len(_INDICES), len(_SOURCES), figsize=(13, 6.2), squeeze=False)
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.1, top=0.9, wspace=0.22, hspace=0.35)
    width = 0.8 / len(controllers)
    for i, (index, ylabel) in enumerate(_INDICES):
        for j, (source, title) in enumerate(_SOURCES):
            ax = axes[i][j]
            top = 0.0
            for k, c in enumerate(controllers):
                xs, hs = [], []
                for g, grp in enumerate(groups):
                    v = grp["values"].get(source, {}).get(c, {})
                    val = v.get(index)
                    x = g + (k - (len(controllers) - 1) / 2) * width
                    if isinstance(val, (int, float)) and math.isfinite(val):
                        xs.append(x)
                        hs.append(val)
                        top = max(top, val)
                    else:
                        ax.text(x, 0, v.get("text", "n/a"), rotation=90, ha="center", va="bottom",
                                fontsize=6, color=COLORS[c])
                ax.bar(xs, hs, width=width, color=COLORS[c], label=LABELS[c])
            ax.set_xticks(range(len(groups)))
            ax.set_xticklabels([g["label"] for g in groups], fontsize=7)
            ax.set_ylabel(ylabel)
            ax.set_xlim(-0.5, len(groups) - 0.5)
            ax.set_ylim(0, top * 1.15 if top > 0 else 1.0)
            if i == 0:
                ax.set_title(title, fontsize=9)
            ax.grid(True, axis="y", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"{spec['title']}: settling time and overshoot per condition and controller "
                 f"(cf. the paper's {spec['paper_figures']}); primary configuration, noise seed 0", fontsize=9)
    fig.savefig(path, dpi=DPI, format="png")  # the temporary name says nothing of the format
    plt.close(fig)


def make_figure(spec: dict[str, Any]) -> str:
    """Draw ``spec`` (from ``response_spec``, ``summary_spec`` or ``swingup_spec``) to its PNG;
    returns the path."""
    Path(spec["path"]).parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(spec["path"]) as tmp:
        {"response": _response, "summary": _summary, "swingup": _swingup}[spec["kind"]](spec, tmp)
    return spec["path"]
