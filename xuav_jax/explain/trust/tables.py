"""The trust suite's report: the Markdown tables and the deletion / insertion curves."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

from xuav_jax.explain.trust.bars import BARS
from xuav_jax.explain.trust.windows import K_BAR
from xuav_jax.files import save_figure
from xuav_jax.sim import features

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)

def markdown(report: dict) -> str:
    """The tables: bars per configuration, then the benchmark details."""
    res = report["results"]
    head = ["method", "del. ratio k=3 (mean / vacant)", "beats random (mean / vacant)", "direction (mean / vacant)",
            "Jaccard 1% / 5%", "same text 1% / 5%", "Spearman full rand.", "ms / window (+visual)", "bars"]
    lines = [f"Explanation trust suite: {report['explained_actions']} explained actions in {report['windows']} windows "
             f"({', '.join(f'{k} {v}' for k, v in report['windows_per_scene'].items())}), policy "
             f"`{Path(report['policy']['checkpoint']).name}` ({report['policy']['checkpoint_sha256'][:12]}), "
             f"{report['device']}. Default chosen by the numbers: **{report['chosen_default']}** (the most bars "
             "passed, then the smallest summed shortfall as a fraction of each missed bar).", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in res.items():
        d, s, dirn = r["deletion"], r["stability"], r["direction"]
        passed = sum(b["pass"] for b in r["bars"].values())
        row = [f"`{name}`",
               f"{d['mean']['k3_ratio']:.2f} / {d['vacant']['k3_ratio']:.2f}",
               f"{100 * d['mean']['k3_beats_random']:.0f}% / {100 * d['vacant']['k3_beats_random']:.0f}%",
               f"{100 * dirn['mean']['agree']:.0f}% / {100 * dirn['vacant']['agree']:.0f}%" if "mean" in dirn else "-",
               f"{s['1%']['jaccard']:.2f} / {s['5%']['jaccard']:.2f}",
               f"{100 * s['1%']['identical_text']:.0f}% / {100 * s['5%']['identical_text']:.0f}%",
               f"{r['randomisation']['cascade_full']['abs']:.2f}",
               f"{r['ms_per_window']:.2f} ({r['ms_per_window_with_visual']:.1f}); median {r['ms_per_window_median']:.2f}",
               f"{passed}/{len(BARS)}"]
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "Bars: " + "; ".join(f"{v[2]}" for v in BARS.values()) + ".", ""]
    lines += steady_table(report)
    c = report.get("ceiling")
    if c:
        lines += [f"Ceiling (not a method): the best triple by exhaustive search over all {c['triples']} triples, "
                  f"for {c['explained_actions']} explained actions, beats random-3 (mean / vacant deletion) in "
                  + "; ".join(f"{100 * c[k]['mean']['beats_random']:.0f}% / {100 * c[k]['vacant']['beats_random']:.0f}% "
                              f"(x{c[k]['mean']['ratio']:.2f} / x{c[k]['vacant']['ratio']:.2f}) when chosen for "
                              f"{k[len('best_for_'):]}" for k in ("best_for_mean", "best_for_vacant", "best_for_both"))
                  + ".", ""]
    lines += [
              "| method | signed k=3 ratio (mean / vacant) | signed beats random (mean / vacant) | del. area top / "
              "random / bottom (mean ref.) | ins. area top / random / bottom (mean ref.) | AIM | AUM | PGI | PGU | "
              "RIS max (median) | Spearman cascade head / +hidden_1 / full | per layer h0 / h1 / head | signed Spearman "
              "full | top-3 Jaccard full rand. | vacant picks |", "|" + "---|" * 15]
    for name, r in res.items():
        d = r["deletion"]
        a = d["mean"]["area"]
        x, rz = r["xrl_bench"], r["randomisation"]
        signed = {k: d[k]["k3_top_signed_removed"] / max(d[k]["k3_random_signed_removed"], 1e-12) for k in d}
        lines.append("| " + " | ".join([
            f"`{name}`",
            f"{signed['mean']:.1f} / {signed['vacant']:.1f}",
            f"{100 * d['mean']['k3_signed_beats_random']:.0f}% / {100 * d['vacant']['k3_signed_beats_random']:.0f}%",
            " / ".join(f"{a[o]['deletion']:.3f}" for o in ("top", "random", "bottom")),
            " / ".join(f"{a[o]['insertion']:.3f}" for o in ("top", "random", "bottom")),
            f"{x['AIM']:.2f}", f"{x['AUM']:.2f}", f"{x['PGI']:.3f}", f"{x['PGU']:.3f}",
            f"{x['RIS_max']:.3g} ({x['RIS_median']:.3g})",
            " / ".join(f"{rz[t]['abs']:.2f}" for t in ("cascade_head", "cascade_head_hidden_1", "cascade_full")),
            " / ".join(f"{rz[t]['abs']:.2f}" for t in ("only_hidden_0", "only_hidden_1", "only_head")),
            f"{rz['cascade_full']['signed']:.2f}", f"{rz['cascade_full']['top3_jaccard']:.2f}",
            f"{100 * r['vacant_picks']:.0f}%"]) + " |")
    lines += ["", "Signed: the explained direction removed, s * (a(x) - a(x with the 3 deleted)), instead of the "
              "magnitude of the change. "
              f"Deletion areas: mean over k = 1..{report.get('features', features.NUM_FEATURES)} of the explained "
              "direction removed (action units); "
              "AIM/AUM: share of classes unchanged with the 3 most/least |attribution| features zeroed (lower/higher "
              "is better); PGI/PGU: mean |action change| with them noised (higher/lower is better); RIS: lower is "
              "better.", ""]
    for name, r in res.items():
        failed = [f"{k} {b['value']:.3g} (bar {b['bar']}, short by {b['short_by']:.3g})"
                  for k, b in r["bars"].items() if not b["pass"]]
        lines.append(f"* `{name}`: " + ("every bar holds" if not failed else "fails " + "; ".join(failed)))
    return "\n".join(lines) + "\n"


def plot_curves(report: dict, kind: str, path: Path) -> None:
    """One panel per configuration: top / random / bottom ``kind`` curves for both references."""
    res = report["results"]
    n = len(res)
    cols = min(4, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), sharex=True, sharey=True, squeeze=False)
    colours = {"top": "#d32f2f", "random": "#757575", "bottom": "#1565c0"}
    for ax, (name, r) in zip(axes.flat, res.items()):
        for ref, style in (("mean", "-"), ("vacant", "--")):
            for order, c in colours.items():
                curve = r["deletion"][ref]["curves"][order][kind]
                ax.plot(np.arange(1, len(curve) + 1), curve, style, color=c, lw=1.2,
                        label=f"{order}-k, {ref} ref." if ax is axes.flat[0] else None)
        ax.axvline(K_BAR, color="k", lw=0.5, ls=":")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes.flat[n:]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("k features")
    what = "explained direction removed" if kind == "deletion" else "explained direction restored"
    for ax in axes[:, 0]:
        ax.set_ylabel(f"{what}\n(action units)", fontsize=8)
    fig.legend(loc="lower right", fontsize=8, ncol=2)
    fig.suptitle(f"{kind} curves, {report['explained_actions']} explained actions (solid: mean reference, "
                 "dashed: vacant)", fontsize=10)
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def steady_table(report: dict) -> list[str]:
    """Lines of the steady windows' table: each method's held-action explanations beside its
    explanations of the paper's windows (k = 3 deletion against random, stability under 1% noise)."""
    res = report["results"]
    if not any(r.get("steady") for r in res.values()):
        return []
    steady = next(r["steady"] for r in res.values() if r.get("steady"))
    lines = [f"Steady windows (no Fig. 2 class, speed or heading held; beyond the paper): "
             f"{steady['held_actions']} held actions in {steady['windows']} windows, explained by the features "
             "that hold each action away from the reference (its summed contributions' sign); the paper's "
             "windows beside them. The gradient names none for a held action (a slope is not a contribution).", "",
             "| method | del. ratio k=3, steady (mean / vacant) | beats random, steady | Jaccard 1%, steady | "
             "same text 1%, steady | del. ratio k=3, paper's windows | same text 1%, paper's windows |",
             "|" + "---|" * 7]
    for name, r in res.items():
        s = r.get("steady")
        if not s:
            continue
        d, p = s["deletion"], r["deletion"]
        lines.append("| " + " | ".join([
            f"`{name}`",
            f"{d['mean']['k3_ratio']:.2f} / {d['vacant']['k3_ratio']:.2f}",
            f"{100 * d['mean']['k3_beats_random']:.0f}% / {100 * d['vacant']['k3_beats_random']:.0f}%",
            f"{s['stability_1%']['jaccard']:.2f}",
            f"{100 * s['stability_1%']['identical_text']:.0f}%",
            f"{p['mean']['k3_ratio']:.2f} / {p['vacant']['k3_ratio']:.2f}",
            f"{100 * r['stability']['1%']['identical_text']:.0f}%"]) + " |")
    return lines + [""]
