"""Flight reports: one self-contained HTML page per evaluation, a glTF export, a flight video.

``python -m xuav_jax.report --scene urban`` is the command (``--help``).  The pieces:

* :mod:`data`   the evaluation recording -> every window's explanation (paper IV) and the
  page's payload (typed arrays, deflated, base64); :func:`data.window_attributions` is the
  one place an attribution method is chosen;
* :mod:`html`   the page: payload, scene and provenance inlined into ``static/report.html``
  with ``static/report.js`` (no network request);
* :mod:`glb`    the scene's obstacles and the flights as one glTF binary (trimesh);
* :mod:`video`  a chase-camera MP4 of one flight with its explanation on every frame
  (MuJoCo's offscreen renderer, EGL or OSMesa).

Every output is written to a temporary file beside it and moved into place
(:func:`xuav_jax.files.atomic_write_bytes`), so an interrupted run leaves the old file or none, never half
of one.
"""

from __future__ import annotations



