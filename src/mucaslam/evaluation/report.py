"""Plots (matplotlib, Agg) and the evaluation report, written as Markdown and as self-contained HTML."""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mucaslam.core.plotting import pyplot

Block = tuple[Any, ...]  # ("h", level, text) | ("p", text) | ("table", headers, rows) | ("img", path, alt)
#                         | ("link", href, text)

PAPER = {"accuracy": 0.926, "f1": 0.924, "chosen": 691.0, "mean_camera": 386.0}


def plot_switch(
    path: Path, timestamps_ns: NDArray[np.int64], cameras: Sequence[str], n_good: NDArray[np.float64],
    present: NDArray[np.bool_], chosen: NDArray[np.int64], title: str = "",
) -> Path:
    """Per-camera good features over time (thin), their mean (black) and the chosen stream (red)."""
    plt = pyplot()
    t = (timestamps_ns - timestamps_ns[0]) / 1e9 if len(timestamps_ns) else np.zeros(0)
    fig, ax = plt.subplots(figsize=(10, 4), dpi=90)
    for k, cam in enumerate(cameras):
        ax.plot(t[present[:, k]], n_good[present[:, k], k], lw=0.7, alpha=0.6, label=cam)
    counts = present.sum(axis=1)
    mean = np.where(counts > 0, np.where(present, n_good, 0).sum(axis=1) / np.maximum(counts, 1), np.nan)
    ax.plot(t, mean, color="black", lw=1.5, ls="--", label="mean camera")
    got = np.where(chosen >= 0, n_good[np.arange(len(chosen)), np.clip(chosen, 0, None)], np.nan)
    ax.plot(t, got, color="red", lw=1.6, label="switch-to-best")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("good features")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, ncol=4, loc="upper right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_roc(path: Path, labels: NDArray[np.bool_], scores: Mapping[str, NDArray[np.float64]]) -> Path:
    from mucaslam.core.metrics import roc_auc, roc_curve

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(4.5, 4.5), dpi=90)
    for name, s in scores.items():
        fpr, tpr = roc_curve(labels, s)
        ax.plot(fpr, tpr, label=f"{name} (AUC {roc_auc(labels, s):.3f})")
    ax.plot([0, 1], [0, 1], color="grey", lw=0.5)
    ax.set_xlabel("false positive rate")
    ax.set_ylabel("true positive rate")
    ax.set_title("good-frame ROC", fontsize=10)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def _f(x: Any, digits: int = 3) -> str:
    if isinstance(x, float):
        return "n/a" if math.isnan(x) else f"{x:.{digits}f}"
    return str(x)


def _pct(x: float, of: float) -> str:
    return _f(100.0 * x / of, 1) if of > 0 else "n/a"


def blocks(result: Mapping[str, Any], plots: Sequence[Path]) -> list[Block]:
    """The report's content, shared by the Markdown and HTML renderers."""
    t1 = result["table1"]
    k = int(result.get("frame_stride", 1))
    sampled = f"; every {k}-th frame of each camera." if k > 1 else "."
    out: list[Block] = [
        ("h", 1, f"Evaluation of {result['preset']} ({result['input']})"),
        ("p", f"Model {result['model']}; sequences {', '.join(result['sequences'])}; {result['frames']} labelled "
              f"frames; good frame = n_good >= {result['threshold']:g}{sampled}"),
        ("h", 2, "Verdict"),
        *[("p", line) for line in result["verdict"]],
        ("h", 2, "Table I: good/bad classification per camera"),
    ]
    rows = [[cam, m["n"], _f(m["accuracy"]), _f(m["f1"]), _f(m["roc_auc"])] for cam, m in t1["per_camera"].items()]
    rows.append(["**mean**", "", _f(t1["mean"]["accuracy"]), _f(t1["mean"]["f1"]), _f(t1["mean"]["roc_auc"])])
    pooled = t1["pooled"]
    rows.append(["all frames pooled", pooled["n"], _f(pooled["accuracy"]), _f(pooled["f1"]), _f(pooled["roc_auc"])])
    rows.append(["paper (real data)", "", _f(PAPER["accuracy"]), _f(PAPER["f1"]), ""])
    out.append(("table", ["camera", "frames", "accuracy", "F1", "ROC-AUC"], rows))
    out.append(("p", "F1 and ROC-AUC are undefined (n/a) for a camera without good frames; the mean skips them."))
    (tn, fp), (fn, tp) = t1["pooled"]["confusion"]
    out += [("p", "Confusion matrix, all cameras pooled (rows: true class):"),
            ("table", ["", "predicted bad", "predicted good"], [["true bad", tn, fp], ["true good", fn, tp]])]
    out.append(("h", 2, "Ranking frames by good features (all evaluated frames)"))
    refs = result.get("references", {})
    rank_rows = [[m, _f(r["spearman"]), _f(r["roc_auc"]), _f(r.get("best_f1", math.nan))]
                 for m, r in result["ranking"].items()]
    rank_rows += [[f"{m} (reference, costs ORB)", _f(r["spearman"]), _f(r["roc_auc"]), _f(r["best_f1"])]
                  for m, r in refs.items()]
    out.append(("table", ["score", "Spearman rho", "ROC-AUC (good/bad)", "best-cut F1"], rank_rows))
    out.append(("p", "Best-cut F1: the F1 at the threshold of the cut of each score that is best on these very "
                     "frames, an optimistic ceiling for comparing scores (Table I uses the model's own cut). "
                     "References: orb-keypoints is ORB's keypoint count on the frame (ORB extraction on every "
                     "camera); previous-frame is the camera's true good-feature count one frame earlier "
                     "(undefined on a camera's first frame: those rows are left out of its columns, and its "
                     "switch-to-best picks nothing there). Where even they fall short of a target, the "
                     "shortfall is the data's, not the model's."))
    for seq, stats in result["switch"].items():
        net = stats["network"]
        out.append(("h", 2, f"Switch-to-best on {seq} ({net['n_timestamps']} frame sets)"))
        tag = {m: " (reference, costs ORB)" for m in refs}
        srows = [[f"chosen by {m}{tag.get(m, '')}", _f(s["chosen"], 1), _f(s["pct_of_oracle"], 1),
                  _f(s["oracle_agreement"], 3), _f(s["switches_per_minute"], 1)] for m, s in stats.items()]
        srows.append(["mean camera", _f(net["mean_camera"], 1), _pct(net["mean_camera"], net["oracle"]), "", ""])
        for cam, v in net["per_camera"].items():
            srows.append([f"fixed {cam}", _f(v, 1), _pct(v, net["oracle"]), "", ""])
        srows.append(["oracle", _f(net["oracle"], 1), "100.0", "1.000", ""])
        srows.append(["paper: chosen / mean camera", f"{PAPER['chosen']:.0f} / {PAPER['mean_camera']:.0f}", "", "", ""])
        out.append(("table", ["stream", "avg good features", "% of oracle", "oracle's camera", "switches/min"], srows))
    for p in plots:
        out.append(("img", p.name, p.stem))
    return out


def to_markdown(content: Sequence[Block]) -> str:
    lines: list[str] = []
    for b in content:
        if b[0] == "h":
            lines += ["#" * b[1] + " " + b[2], ""]
        elif b[0] == "p":
            lines += [b[1], ""]
        elif b[0] == "table":
            lines.append("| " + " | ".join(map(str, b[1])) + " |")
            lines.append("|" + "---|" * len(b[1]))
            lines += ["| " + " | ".join(map(str, r)) + " |" for r in b[2]]
            lines.append("")
        elif b[0] == "img":
            lines += [f"![{b[2]}]({b[1]})", ""]
        elif b[0] == "link":
            lines += [f"[{b[2]}]({b[1]})", ""]
    return "\n".join(lines)


def to_html(content: Sequence[Block], title: str) -> str:
    def cell(x: Any) -> str:
        s = str(x)
        bold = s.startswith("**") and s.endswith("**")
        s = html.escape(s.strip("*") if bold else s)
        return f"<b>{s}</b>" if bold else s

    body: list[str] = []
    for b in content:
        if b[0] == "h":
            body.append(f"<h{b[1]}>{html.escape(b[2])}</h{b[1]}>")
        elif b[0] == "p":
            body.append(f"<p>{html.escape(b[1])}</p>")
        elif b[0] == "table":
            head = "".join(f"<th>{cell(h)}</th>" for h in b[1])
            rows = "".join("<tr>" + "".join(f"<td>{cell(c)}</td>" for c in r) + "</tr>" for r in b[2])
            body.append(f"<table><tr>{head}</tr>{rows}</table>")
        elif b[0] == "img":
            body.append(f'<p><img src="{html.escape(b[1])}" alt="{html.escape(b[2])}"></p>')
        elif b[0] == "link":
            body.append(f'<p><a href="{html.escape(b[1])}">{html.escape(b[2])}</a></p>')
    style = ("body{font-family:sans-serif;max-width:60em;margin:2em auto}table{border-collapse:collapse}"
             "td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}img{max-width:100%}")
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{style}</style></head><body>{''.join(body)}</body></html>\n")


def recordings(out: Path, given: Path | None = None) -> list[Path]:
    """The Rerun recordings a report links: ``given`` (if it exists) and every ``.rrd`` in ``out``."""
    found = [given] if given is not None and Path(given).is_file() else []
    found += [p for p in sorted(Path(out).glob("*.rrd")) if given is None or p.resolve() != Path(given).resolve()]
    return found


def recording_blocks(out: Path, paths: Sequence[Path]) -> list[Block]:
    """A section linking each recording (relative to the report where it lies below it)."""
    if not paths:
        return []
    content: list[Block] = [("h", 2, "Rerun recording"),
                            ("p", "Cameras, scores, choices and trajectories over time: open the file with "
                                  "'rerun FILE.rrd' (extra mucaslam[rerun]); docs/view.md lists what it shows.")]
    for p in paths:
        href = str(p.relative_to(out)) if p.is_relative_to(out) else str(p.resolve())
        content.append(("link", href, p.name))
    return content


def write_report(out: Path, result: Mapping[str, Any], plots: Sequence[Path], recordings: Sequence[Path] = ()) -> Path:
    """Write ``report.md`` and ``report.html`` (PNG plots beside them, links to ``recordings``); returns the HTML."""
    from mucaslam.core.atomic import write_text_atomic

    content = blocks(result, plots) + recording_blocks(Path(out), recordings)
    write_text_atomic(out / "report.md", to_markdown(content))
    write_text_atomic(out / "report.html", to_html(content, f"mucaslam evaluation: {result['preset']}"))
    return out / "report.html"
