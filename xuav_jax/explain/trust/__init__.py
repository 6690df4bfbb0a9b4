"""Can the explanations be trusted?  Every attribution method against the same tests.

``python -m xuav_jax.explain.trust`` reads the evaluation recordings of both scenes
(``runs/eval/<scene>/episodes.npz``; re-made with ``python -m xuav_jax.eval``'s defaults when
missing or flown by other weights), takes up to ``--windows-per-scene`` non-overlapping
windows of 5 steps with a distinguishable action (Fig. 2) from each, and for every method of
:data:`xuav_jax.explain.attribution.METHODS` (each method with a reference once per reference)
measures, per explained action (a window's velocity or yaw-rate action with a class other
than ``-``; ``s`` = +1 for an increase / right turn, -1 for a decrease / left turn):

* **Deletion / insertion** (k = 1..F, F = 29 features for the 5 x 5 grid; references ``mean`` and ``vacant``): the features are
  ranked by ``s * attribution`` (most supportive first, as the text chooses them); deleting
  the top k (setting them to the reference at every step of the window) should remove the
  most of the explained direction, ``D_k = s * (a(x) - a(x with top k deleted))``; inserting
  them into the reference should restore it, ``I_k = s * (a(reference with top k of x) -
  a(reference))`` (``a``: the window-mean action).  Top-k, random-k (``--random-draws``
  random orders per action, the same for every method) and bottom-k; areas are the mean
  over k.  The bar at k = 3: ``|a(x) - a(x with top 3 deleted)|`` against the same for 3
  random features: ratio of the means, and the share of explained actions where the top 3
  move the action more than a random 3 (averaged over the random draws).
* **XRL-Bench at k = 3** (Xiong et al., KDD 2024; ``fuxiAIlab/xrl-bench``, features ranked by
  ``|attribution|``): AIM / AUM, the share of explained actions whose class is unchanged
  when the 3 most / least important features are zeroed (their "accuracy" for a discrete
  action; lower AIM and higher AUM are better); PGI / PGU, the mean ``|a(x) - a(x')|`` when
  those features get Gaussian noise of 0.5 times their recording standard deviation (higher
  PGI, lower PGU are better); RIS, ``||(e - e') / max(e, 0.001)|| / ||(x - x') / max(x,
  0.001)||`` with every feature so perturbed (their clipping, as written; the max over
  explained actions is XRL-Bench's number, the median is shown beside it; lower is better).
* **Model-parameter randomisation** (Adebayo et al. 2018): the actor's layers re-initialised
  (Flax's default: LeCun-normal kernels, zero biases; the observation normaliser kept),
  cascading from the head down and one layer at a time; Spearman rank correlation over the
  F features between the attribution of the trained and the randomised policy, of
  ``|attribution|`` (the bar) and signed.
* **Stability**: Gaussian noise of 1 % and 5 % of each feature's standard deviation over its
  scene's recording (XRL-Bench's scaling; at 1 % the paper's gradient keeps its top-3 set in
  about 85 % of cases, the issue's figure) on every step of the window, depth cells kept in
  [0, 1]; the top-3 sets' Jaccard index and the share of identical text lines.
* **Direction**: the share of chosen features (the text's) whose own deletion removes some of
  the explained direction, ``s * (a(x) - a(x with feature i deleted)) > 0``, against each
  reference; the bar takes the method's own reference (what its contributions are measured
  against), the gradient, having none, the worse of the two.
* **Steady windows** (beyond the paper; :mod:`xuav_jax.explain.classes`): up to
  ``--steady-windows-per-scene`` non-overlapping windows with no Fig. 2 class and a held speed or
  heading; each held action is explained by the features that hold it away from the
  reference (the sign of its summed contributions, :func:`xuav_jax.explain.text.held_line`).
  For every method with a reference: the k = 3 deletion bar against random features (both
  references) and the top-3 Jaccard and identical text under 1 % noise, reported beside the
  paper's windows.
* **Time per window**: one window's attribution and text on this CPU (jitted; the bar takes
  the smallest of 5 rounds' medians, as other processes on a shared CPU only add time, and
  the overall median is shown too), and the visual (re-render, flood fill, PNG) on top.

The library is :mod:`.windows` (the explained windows, the jitted policy calls), :mod:`.metrics`,
:mod:`.timing`, :mod:`.bars` (the bars and the choice), :mod:`.suite` (:func:`run_suite`, every
configuration) and :mod:`.tables` (Markdown and curves); ``__main__`` is the command.

Writes ``<out-dir>/<tag>.json``, ``<tag>_deletion.png`` and ``<tag>_insertion.png`` (one panel
per method) and ``<tag>.md`` (the tables); prints the bars and the method they choose.
``--set env.PATH=VALUE`` / ``--env.PATH V``: the env a re-made recording and the visual fly.
"""

from __future__ import annotations

from xuav_jax.explain.trust.windows import (  # noqa: F401
    CHUNK,
    K_BAR,
    LAYERS,
    NOISE_LEVELS,
    RESULTS,
    SCENES,
    WINDOW,
    XRL_NOISE_STD,
    _chunked,
    build_windows,
    chunked,
    load_recordings,
    make_actions,
    make_curves,
    scene_windows,
    Windows,
)
from xuav_jax.explain.trust.metrics import (  # noqa: F401
    ceiling,
    chosen_features,
    class_kept,
    deletion_metrics,
    direction_metrics,
    held_chosen,
    held_signs,
    jaccard,
    noisy,
    randomisation_metrics,
    randomised_params,
    rankings,
    single_deletion_effects,
    spearman_rows,
    stability_metrics,
    steady_metrics,
    text_lines,
    vacant_share,
    xrl_bench,
)
from xuav_jax.explain.trust.timing import (  # noqa: F401
    time_per_window,
    time_visual,
)
from xuav_jax.explain.trust.bars import (  # noqa: F401
    BARS,
    bar_values,
    check_bars,
    choose_default,
    config_names,
    relative_shortfall,
)
from xuav_jax.explain.trust.suite import (  # noqa: F401
    evaluate_config,
    run_suite,
)
from xuav_jax.explain.trust.tables import (  # noqa: F401
    markdown,
    plot_curves,
    steady_table,
)
