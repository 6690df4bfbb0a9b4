"""The trust suite's bars, and the choice of the default attribution method by them."""

from __future__ import annotations

from xuav_jax.explain.attribution import METHODS, REFERENCES

BARS = {
    "deletion_ratio_k3": (">=", 3.0, "top-3 deletion moves the action >= 3x as much as random-3 (both references)"),
    "beats_random_k3": (">=", 0.90, "top-3 beats random-3 in >= 90% of explained actions (both references)"),
    "direction_agreement": (">=", 0.90, "chosen features push the explained way in >= 90% (own reference)"),
    "jaccard_1pct": (">=", 0.95, "top-3 Jaccard >= 0.95 under 1% noise"),
    "identical_text_1pct": (">=", 0.90, "identical text >= 90% under 1% noise"),
    "spearman_full_randomisation": ("<=", 0.20, "Spearman (|attribution|) <= 0.2 after full randomisation"),
    "ms_per_window": ("<=", 5.0, "attribution + text <= 5 ms per window"),
    "ms_per_window_with_visual": ("<=", 100.0, "with the visual <= 100 ms per window"),
}


def bar_values(r: dict) -> dict:
    """The numbers the bars are checked on: deletion the worse of the two references, direction
    the method's own reference (the worse of the two for the gradient)."""
    refs = list(r["deletion"])
    own = [r["attribution_reference"]] if r["attribution_reference"] else refs
    return {
        "deletion_ratio_k3": min(r["deletion"][k]["k3_ratio"] for k in refs),
        "beats_random_k3": min(r["deletion"][k]["k3_beats_random"] for k in refs),
        "direction_agreement": min(r["direction"][k]["agree"] for k in own) if refs[0] in r["direction"] else 0.0,
        "jaccard_1pct": r["stability"]["1%"]["jaccard"],
        "identical_text_1pct": r["stability"]["1%"]["identical_text"],
        "spearman_full_randomisation": r["randomisation"]["cascade_full"]["abs"],
        "ms_per_window": r["ms_per_window"],
        "ms_per_window_with_visual": r["ms_per_window_with_visual"],
    }


def check_bars(values: dict) -> dict:
    """``{bar: {"value", "bar", "pass", "short_by"}}``."""
    out = {}
    for name, (op, bar, _) in BARS.items():
        v = values[name]
        ok = v >= bar if op == ">=" else v <= bar
        out[name] = {"value": v, "bar": f"{op} {bar:g}", "pass": bool(ok),
                     "short_by": 0.0 if ok else float(abs(v - bar))}
    return out


def relative_shortfall(bars: dict) -> float:
    """Sum over the failed bars of how far each misses, as a fraction of the bar."""
    return float(sum(b["short_by"] / abs(BARS[name][1]) for name, b in bars.items() if not b["pass"]))


def choose_default(results: dict) -> str:
    """The configuration passing the most bars; among those, the one nearest to passing the rest
    (smallest :func:`relative_shortfall`), then the best worst-reference k = 3 ratio."""
    def key(name):
        bars = results[name]["bars"]
        return (sum(b["pass"] for b in bars.values()), -relative_shortfall(bars), bars["deletion_ratio_k3"]["value"])
    return max(results, key=key)


def config_names(methods: list[str]) -> list[tuple[str, str, str | None]]:
    """(label, method, attribution reference) of every configuration: a method with a
    reference once per reference, ``method@reference``."""
    out = []
    for m in methods:
        if METHODS[m].uses_reference:
            out += [(f"{m}@{r}", m, r) for r in REFERENCES]
        else:
            out.append((m, m, None))
    return out
