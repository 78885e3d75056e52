"""Write the reproduction: REPORT.md, results.json, per-table CSV/JSON, console tables.

Everything here formats results that ``ipmj.experiments.analysis`` computed; nothing is
simulated or judged here (the verdicts' words: ``ipmj.experiments.verdict_text``). Every file
is written whole (``ipmj.files``). An index of a response that did not settle is written
``not settled`` in every table, CSV and console text, never as a number.

REPORT.md opens with its conclusion. Sections that other parts of ipmj add (the tuning's
convergence figure, the readings of the paper) are functions ``(doc, out) -> lines``
passed to ``write_report(..., sections=...)``: each returns its markdown lines (its own
``##`` heading first) or None to leave nothing, and is placed after the claims.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ipmj import files
from ipmj.experiments import physical_limit
from ipmj.experiments.analysis import NOT_SETTLED
from ipmj.experiments.readings_section import render as render_readings
from ipmj.experiments.tables import (
    GAINS, INDEX_KEYS, SECTION_CONFIGURATION, SUMMARIES, TABLES, TableDef, other_configuration,
)
from ipmj.experiments.verdict_text import claims_section, conclusion
from ipmj.experiments.verdicts import RESOLUTION

__all__ = ["markdown_table", "console_table", "csv_rows", "write_json", "write_table_files", "write_report", "clean",
           "ReportSection"]

#: A section of REPORT.md that another part of ipmj adds: ``(doc, out) -> markdown lines | None``.
ReportSection = Callable[[dict[str, Any], Path], "list[str] | None"]

_SHORT = {"settling_time": "Ts (s)", "overshoot_pct": "OS (%)", "steady_state_error": "SSE"}


def clean(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by None (strict JSON)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    return obj


def write_json(path: Path, data: Any) -> None:
    """``data`` (non-finite floats as null) as JSON at ``path``, written whole; folders made."""
    path.parent.mkdir(parents=True, exist_ok=True)
    files.write_json(path, clean(data), indent=1)


def _num(v: Any, digits: int = 4) -> str:
    if v is None:
        return "—"
    if isinstance(v, str):
        return v
    return f"{v:.{digits}f}"


def _ratio(v: float | None) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v:.2f}".replace("-0.00", "0.00")


def _f4(v: float) -> str:
    text = f"{v:.4f}"
    return "0.0000" if text == "-0.0000" else text


def _stat(s: dict[str, Any] | None) -> str:
    if s is None:
        return "—"
    if s["low"] is None:
        return f"{_f4(s['mean'])} (n={s['n']})"
    return f"{_f4(s['mean'])} [{_f4(s['low'])}, {_f4(s['high'])}] (n={s['n']})"


def _indices(tdef: TableDef) -> list[str]:
    return [INDEX_KEYS[k] for k in tdef.paper_indices]


def markdown_table(tdef: TableDef, by_gains: dict[str, dict[str, Any]], bound: dict[str, Any] | None = None) -> str:
    """The table for one configuration: paper beside ours, one row per (gains, controller).

    ``by_gains``: gains -> ``analysis.table_result``. ``bound``: the table's physical limit
    (``ipmj.experiments.physical_limit.table_bounds``): with one, a ``time-optimal`` row and a
    column of each settling time divided by it.
    """
    idx = _indices(tdef)
    noisy = tdef.noisy
    has_bound = bound is not None and "settling_time" in bound
    head = ["gains", "controller"]
    for k in idx:
        unit = tdef.unit if k == "steady_state_error" else ""
        name = _SHORT[k] + (f" ({unit})" if unit else "")
        head += [f"{name} paper", f"{name} ours", "ours/paper"]
        if k == "settling_time" and has_bound:
            head.append("Ts ours/time-optimal")
    k_seeds = None
    if noisy:
        any_entry = next(iter(next(iter(by_gains.values()))["controllers"].values()))
        k_seeds = any_entry["seeds"]["k"]
        plural = "s" if k_seeds != 1 else ""
        head += [f"{_SHORT[k]}{' (' + tdef.unit + ')' if k == 'steady_state_error' else ''} over {k_seeds} "
                 f"seed{plural}: mean [95% t-interval] of the settled" for k in idx] + [f"fell of {k_seeds}"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    # The design LQR is a row of its own, beside the tuned and the paper's; a plug-in's row
    # (``plugin_rows.ROW``) last, under its own gain set.
    for key in [g for g in GAINS if g in by_gains] + [k for k in by_gains if k not in GAINS]:
        for c, e in by_gains[key]["controllers"].items():
            row = [by_gains[key]["gains"], f"`{c}`" if key not in GAINS else c]
            for k in idx:
                pk = {v: kk for kk, v in INDEX_KEYS.items()}[k]
                # A run that did not complete says so once, in its settling-time cell.
                ours = e["text"][k] if (e["status"] == "completed" or k == "settling_time") else "—"
                ratio = _ratio(e["ratio"][k]) if e["settled"] else "—"
                row += [_num(e["paper"].get(pk)), ours, ratio]
                if k == "settling_time" and has_bound:
                    row.append(f"{e['ours']['settling_time'] / bound['settling_time']:.2f}" if e["settled"] else "—")
            if noisy:
                s = e["seeds"]
                row += [_stat(s["indices"][k]) for k in idx]
                extra = []
                if s["not_settled"]:
                    extra.append(f"{s['not_settled']} not settled")
                if s["errors"]:
                    extra.append(f"{s['errors']} errors")
                row.append(f"{s['fell']}/{s['k']}" + (f" ({', '.join(extra)})" if extra else ""))
            lines.append("| " + " | ".join(row) + " |")
    if has_bound:
        row = ["time-optimal", f"bound on {bound['note']}"]
        for k in idx:
            if k == "settling_time":
                lower = bound.get("lower")
                low = f", lower bound {lower:.3f}" if lower is not None else ""
                row += ["—", f"{bound['settling_time']:.3f}{low}", "—", "1.00"]
            else:
                row += ["—", "—", "—"]
        row += ["—"] * (len(head) - len(row))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def console_table(tdef: TableDef, table_json: dict[str, Any]) -> str:
    """What ``experiments/table_NN.py`` prints: the table on both configurations."""
    out = [f"Table {tdef.id} ({tdef.section}): {tdef.title}",
           f"  measured: {tdef.measure} ({tdef.unit}); reference: {tdef.reference['text']}; condition: {tdef.condition}"]
    for conf in (tdef.primary_configuration, other_configuration(tdef.primary_configuration)):
        tag = "primary" if conf == tdef.primary_configuration else "other"
        out += ["", f"{conf} configuration ({tag})", markdown_table(tdef, table_json["results"][conf])]
    if table_json.get("figure"):
        out += ["", f"figure: {table_json['figure']}"]
    return "\n".join(out)


def csv_rows(tdef: TableDef, table_json: dict[str, Any]) -> list[dict[str, Any]]:
    """Flat rows (one per configuration, gains, controller) for the table's CSV."""
    rows = []
    for conf, by_gains in table_json["results"].items():
        for tr in by_gains.values():
            for c, e in tr["controllers"].items():
                row: dict[str, Any] = {"table": tdef.id, "configuration": conf, "gains": tr["gains"], "controller": c,
                                       "status": e["status_text"], "settled": e["settled"]}
                for pk, k in INDEX_KEYS.items():
                    if pk not in tdef.paper_indices:
                        continue
                    row[f"{k}_paper"] = e["paper"].get(pk)
                    # A response that did not settle has no index: the words, never a number.
                    row[f"{k}_ours"] = NOT_SETTLED if e["state"] == NOT_SETTLED else e["ours"][k]
                    row[f"{k}_ratio"] = e["ratio"][k] if e["settled"] else None
                if "seeds" in e:
                    s = e["seeds"]
                    row.update(seeds=s["k"], fell=s["fell"], not_settled=s["not_settled"], errors=s["errors"])
                    for pk, k in INDEX_KEYS.items():
                        if pk in tdef.paper_indices:
                            st = s["indices"][k] or {}
                            for f in ("mean", "low", "high", "n"):
                                row[f"{k}_{f}"] = st.get(f)
                row["log"] = e.get("log")
                rows.append(row)
    return rows


def write_table_files(out: Path, tdef: TableDef, table_json: dict[str, Any]) -> dict[str, str]:
    """``tables/table_NN.json`` and ``.csv``; returns their paths relative to ``out``."""
    stem = out / "tables" / f"table_{tdef.number:02d}"
    write_json(stem.with_suffix(".json"), table_json)
    rows = csv_rows(tdef, table_json)
    buf = io.StringIO()
    fields = list(dict.fromkeys(k for r in rows for k in r))
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else (f"{v:.6g}" if isinstance(v, float) else v)) for k, v in r.items()})
    files.write_text(stem.with_suffix(".csv"), buf.getvalue())
    return {"json": os.path.relpath(stem.with_suffix(".json"), out), "csv": os.path.relpath(stem.with_suffix(".csv"), out)}


# --- REPORT.md --------------------------------------------------------------------------------


def _fmt_ev(ev: list[list[float]]) -> str:
    return ", ".join(f"{re:.4g}{im:+.4g}j" if abs(im) > 0 else f"{re:.4g}" for re, im in ev)


def _errata_section(e: dict[str, Any] | None) -> list[str]:
    if e is None:
        return ["(the errata could not be computed)"]
    if "error" in e:
        return [f"(the errata could not be computed: {e['error']})"]
    lines = []
    lag = e["lagrangian_equilibrium"]
    lines.append(f"1. {lag['finding']} A[1,0] of (1) = {lag['A10']:.6g} 1/s² (hanging model: "
                 f"{lag['A10_expected_hanging']:.6g}); eigenvalues {_fmt_ev(lag['eigenvalues'])}.")
    pa = e["printed_A"]
    lines.append(f"2. {pa['finding']} Printed {pa['A10_printed']:.6g}, derived {pa['A10_derived']:.6g} "
                 f"(ratio {pa['ratio_derived_over_printed']:.6g}).")
    e6 = e["equation_6"]
    lines.append(f"3. {e6['finding']} max |(6) − (1)| = {e6['max_abs_eq6_minus_eq1']:.4g}; after removing the "
                 f"extra terms {e6['max_abs_difference_minus_extra_terms']:.2g} ({'; '.join(e6['extra_terms'])}).")
    k = e["reported_K"]
    kr = ", ".join(f"{v:.4f}" for v in k["K_reported"])
    kh = ", ".join(f"{v:.4f}" for v in k["K_lqr_hanging"])
    ku = ", ".join(f"{v:.4f}" for v in k["K_lqr_upright"])
    verdicts = "; ".join(f"{n}: {v}" for n, v in k["closed_loop_verdicts"].items())
    lines.append(f"4. {k['finding']} Reported K = [{kr}]; LQR of the hanging model [{kh}]; of the upright "
                 f"model [{ku}]. A − B K_reported: {verdicts}.")
    ap = e["angle_pid_gain"]
    lines.append(f"5. {ap['finding']} Kp = {ap['kp_angle']} N/rad < (M+m) g = {ap['required_minimum_(M+m)g']:.4g} N/rad.")
    px = e["position_pid_alone"]
    cl = "; ".join(f"{c}: Table II gains {v['verdict']}, stable in sweep {v['stable_in_random_sweep']}/2000"
                   for c, v in px["closed_loop"].items())
    lines.append(f"6. {px['finding']} {cl}.")
    return lines


def _rel(path: str | None, out: Path) -> str | None:
    return None if path is None else os.path.relpath(path, out)


def write_report(out: Path, doc: dict[str, Any], *, sections: Sequence[ReportSection] = ()) -> Path:
    """REPORT.md in ``out`` from the results document ``doc`` (what results.json holds),
    written whole. It opens with ``## Conclusion``; ``sections`` (module docstring) come
    after the claims, in order."""
    meta = doc["meta"]
    tables = doc["tables"]
    k = meta["seeds"]
    limit = meta.get("force_limit")
    limit_text = f"{limit:g} N" if limit is not None else "none"
    quick = f" (quick: {meta['horizons'].get('position', 0):g} s horizons, {k} seeds — a smoke test, not the paper protocol)"
    plant = meta.get("plant")
    lines: list[str] = [
        '# Reproduction of "Hybrid Fuzzy Control of Nonlinear Inverted Pendulum System" on MuJoCo'
        + (f", on the plant {plant['name']}" if plant else ""),
        "",
    ]
    if plant:
        p = plant["params"]
        lines += [f"Every table runs on the plant **{plant['name']}** (`{plant['path']}`) in place of Table I: "
                  f"M = {p['M']:.4g} kg, m = {p['m']:.4g} kg, l = {p['l']:.4g} m, cart damping "
                  f"{p['cart_damping']:.4g} N s/m, pivot damping {p['pivot_damping']:.4g} N m s/rad, dry friction "
                  f"{p['cart_coulomb']:.4g} N. The controllers keep the gains tuned on Table I's plant.", ""]
    opening = physical_limit.opening_table(doc)
    if opening:
        lines += ["The paper's claims at a glance: its size of each improvement, ours over the independent tunes "
                  "(the range of our ratio a/b), and whether physics allows the paper's size against our tuned rival "
                  "under the actuator limit (the time-optimal bounds of [The physical limit](#the-physical-limit)).",
                  "", *opening, ""]
    lines += conclusion(doc)
    lines += [
        "",
        "## Protocol",
        "",
        f"Made by `{meta['command']}`{quick if meta['quick'] else ''}: "
        f"{meta['runs']} distinct runs on {meta['jobs']} processes in {meta['wall_s']:.1f} s. "
        f"Horizons: {', '.join(f'{k_} {v:g} s' for k_, v in meta['horizons'].items())}; "
        f"noise seeds 0..{k - 1} (K = {k}) for the disturbance tables; the plant's actuator limit "
        f"{limit_text} in every run. All numbers: [results.json](results.json); per table: [tables/](tables/).",
        "",
        "- **Configurations** (docs/design.md). The same MJCF runs with the pendulum `upright` or `hanging`; each "
        "section is judged where its protocol makes physical sense, and the other configuration is reported "
        "in [a section of its own](#the-other-configuration).",
    ]
    for section, (conf, why) in SECTION_CONFIGURATION.items():
        lines.append(f"  - Section {section} runs on **{conf}**: {why}")
    lines += [
        "- **Gain sets.** `paper`: the paper's numbers verbatim (Tables II-III, its printed K); `design`: the "
        "paper's LQR design procedure carried out on the correct model, equations (8)-(11) with its "
        "Q = diag(1, 9, 230, 180) and R = 1.5 on the linearisation of the run's configuration, N from "
        "equation (11) (only LQR has one: the paper gives only numbers for the others); `tuned`: the "
        f"testbed's own tuning, the same robust cost, actuator limit and convergence rule for every controller (the Tuning section) (`ipmj/tuned_gains.json`: "
        f"{meta['tuned_gains']}). Every run has the actuator limit {limit_text}, the limit the tuning works under.",
        "- **Baselines.** Each claim is judged three times: every controller tuned (the fair comparison); the "
        "tuned hybrid and PID against the `design` LQR (the paper's own procedure, done right); and every "
        "controller with the paper's printed gains. The tables show the `design` LQR as a row of its own.",
        "- **Indices** (`ipmj.indices.evaluation`): settling time in a 2% band (steps: of the step, around the final "
        "value, the mean of the last 5% of the record; the pendulum angle, regulated to 0: of its largest "
        "excursion; under input noise the angle's band is the larger of that and 5 times the RMS of the last "
        "20% of the record, so that the noise cannot keep a settled angle out of it, `ipmj.indices.settling`), a "
        "response counting as settled only if it stays in its band over that last 5%; percent overshoot; "
        "steady-state error (reference − output, mean of the last 5% of the record). A run that fell shows "
        f"`fell at t s`, one that could not be made `error: ...`; every index of a response that did not settle "
        f"shows `{NOT_SETTLED}`, never a number.",
        f"- **Noise.** The paper shows one realisation; the tables give seed 0 and, beside it, the mean and a "
        f"95% Student-t interval over seeds 0..{k - 1} of the runs that settled (runs that fell or did not "
        "settle are counted, never averaged).",
        "- **Verdicts** (`ipmj.experiments.verdicts`): `holds`, `does not hold` or `inconclusive`. Under noise, "
        "seed s of one controller is paired with seed s of the other (the same noise realisation) and the "
        "claim holds only where the 95% interval of the paired difference lies on the claimed side, does not "
        "hold where it lies on the other side, and is inconclusive otherwise (Student-t interval of the mean "
        "difference; where a run never settled in some pair, the distribution-free interval of the median "
        "difference, which needs 6 pairs). Noise-free tables compare their one run each against a resolution "
        f"of {RESOLUTION['settling_time'] * 1000:g} ms (2 control ticks) for times and "
        f"{RESOLUTION['overshoot_pct']:g} percentage point for overshoot. A fall or a failure to settle is "
        "the worst outcome in every index, on whichever side it is: a rival that falls counts for the hybrid "
        "exactly as the hybrid falling counts against it. Beside each direction: our ratio a/b (with its "
        "interval under noise) against the paper's ratio r, and the paper's size of the improvement judged by "
        "the same test of \"a smaller than r b\": `reached`, `not reached` or `inconclusive`. Where there are "
        "independent tunes (`ipmj/tunes/`), the tuned verdict holds or does not hold only where every tune "
        "agrees, is inconclusive where every tune is, and otherwise `depends on the tune`.",
        "",
        "## Claims",
        "",
    ]
    lines += claims_section(doc["claims"], primary=True)
    if doc.get("readings"):  # ipmj.experiments.readings_section: the verdicts under each reading of the paper
        lines += ["", *render_readings(doc["readings"]).rstrip("\n").split("\n")]
    for section in sections:
        extra = section(doc, out)
        if extra:
            lines += [""] + list(extra)
    lines += ["", *physical_limit.limit_section(doc)]
    lines += ["", "## Tables (primary configuration)", ""]
    for tid, tj in tables.items():
        tdef = TABLES[tid]
        conf = tdef.primary_configuration
        lines += [f"### Table {tid}: {tdef.title} ({tdef.section}, {conf})", "",
                  f"Measured: {tdef.measure} ({tdef.unit}); reference: {tdef.reference['text']}; condition "
                  f"`{tdef.condition}`; the paper's {tdef.paper_figure}; printed caption: "
                  f"\"{tdef.caption_as_printed}\". Files: [{tj['files']['csv']}]({tj['files']['csv']}), "
                  f"[{tj['files']['json']}]({tj['files']['json']}).", ""]
        lines.append(markdown_table(tdef, tj["results"][conf], tj.get("bound")))
        if tj.get("figure"):
            lines += ["", f"![Table {tid}]({tj['figure']})"]
        lines.append("")
    if doc.get("summary_figures"):
        lines += ["## Summary figures", "",
                  "Settling time and overshoot per condition and controller (the paper's Figs. 13-16 and 23-26): "
                  "the paper's reported values, ours with the tuned gains, ours with the paper's gains "
                  "(bars missing where a run fell, did not settle or could not be made; the reason is written "
                  "in their place).", ""]
        for name, path in doc["summary_figures"].items():
            lines += [f"### {SUMMARIES[name]['title']}", "", f"![{name}]({path})", ""]
    lines += ["## Errata of the paper's equations (computed by `ipmj.paper.assessment.errata`)", ""]
    lines += _errata_section(doc.get("errata"))
    lines += ["", "## The other configuration", "",
              "Each table on the configuration it is not judged on (VI.A upright, VI.B hanging), with every gain set.",
              ""]
    for tid, tj in tables.items():
        tdef = TABLES[tid]
        conf = other_configuration(tdef.primary_configuration)
        lines += [f"### Table {tid} on {conf}", "", markdown_table(tdef, tj["results"][conf])]
        if tj.get("figure_other"):
            lines += ["", f"![Table {tid}, {conf}]({tj['figure_other']})"]
        lines.append("")
    lines += ["### Claims on the other configuration", ""]
    lines += claims_section(doc["claims"], primary=False)
    if doc.get("videos"):
        lines += ["", "## Videos", ""] + [f"- [{Path(v).name}]({v})" for v in doc["videos"]]
    if doc.get("logs"):
        lines += ["", "## Run logs", ""] + _logs_section(doc["logs"])
    path = out / "REPORT.md"
    files.write_text(path, "\n".join(lines) + "\n")
    return path


def _logs_section(logs: dict[str, Any]) -> list[str]:
    get_all = f"`{logs['all_command']}`"
    if logs["dir"] is None:
        return [f"No run logs were written (`--logs none`); {get_all} logs every run."]
    d = logs["dir"]
    text = (f"Full-rate, lossless MCAP logs of {logs['logged']} of the {logs['of']} runs "
            f"({logs['bytes'] / 1e6:.1f} MB in all) are in [{d}/]({d}/), one `SCENARIO.mcap` per run "
            f"(`ipmj log FILE`, `ipmj replay FILE`, Foxglove; results.json's `runs` name each run's `log`): "
            f"{logs['rule']}.")
    unlogged = logs.get("not_completed", 0) - logs.get("not_completed_logged", 0)
    if unlogged > 0:
        text += f" {unlogged} of the {logs['not_completed']} runs that did not complete have no log."
    if logs["policy"] != "all":
        text += f" Every run's log: {get_all}."
    if logs.get("layouts"):
        text += (" A Foxglove layout for the logs of each controller, configuration and task (the 3D scene, "
                 "the plots, the log lines; in Foxglove: Layouts, Import from file): "
                 + ", ".join(f"[{c}]({p})" for c, p in logs["layouts"].items()) + ".")
    lines = [text]
    if logs["errors"]:
        lines += ["", f"{len(logs['errors'])} kind(s) of log could not be written: "
                  + "; ".join(f"`{e}`" for e in logs["errors"]) + "."]
    return lines
