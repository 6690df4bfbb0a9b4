// xuav_jax flight report: everything the page shows is drawn here from the inlined data
// (manifest JSON + one deflated blob of typed arrays); nothing is fetched.
// The depth image is re-rendered here from the scene's primitives with the depth camera's exact
// method, every pixel a cell of its own (xuav_jax/sim/depth.py: exact_depth_image, as
// xuav_jax/explain/visual.py's Renderer), so a grid cell's minimum over its pixels is its
// feature, and flood-filled as visual.py does (seed_pixel, flood_fill, visual_rgb);
// tests/test_report_browser.py checks the image, the cell minima and the masks against Python.
"use strict";

(async function main() {
  const T0 = performance.now();
  const M = JSON.parse(document.getElementById("manifest").textContent);
  const A = await decodeBlob(document.getElementById("blob").textContent, M.arrays);
  const tDecoded = performance.now();
  const C = M.constants, NF = M.feature_names.length, WS = M.window_size;
  const EPS = M.episodes;
  const $ = (id) => document.getElementById(id);

  // ------------------------------------------------------------------ data access
  const pose = (k, s) => { const i = EPS[k].pose + s; return [A.xy[2 * i], A.xy[2 * i + 1], A.yaw[i]]; };
  const obsAt = (k, s) => A.obs.subarray((EPS[k].step + s) * NF, (EPS[k].step + s + 1) * NF);
  const actAt = (k, s) => A.action.subarray((EPS[k].step + s) * 2, (EPS[k].step + s + 1) * 2);
  const windowOf = (k, s) => (EPS[k].length < WS ? -1 : Math.min(s, EPS[k].length - WS));
  const vCmd = (a0) => (a0 + 1) * 0.5 * C.v_max;
  const yawCmdDeg = (a1) => a1 * C.omega_max * 180 / Math.PI;
  function windowData(k, w) {
    if (w < 0) return null;
    const i = EPS[k].window + w;
    const chosen = [0, 1].map((a) => Array.from(A.chosen.subarray(i * 6 + a * 3, i * 6 + a * 3 + 3)).filter((x) => x >= 0));
    return {
      start: w, end: w + WS - 1,
      classes: [M.velocity_classes[A.cls[2 * i]], M.yaw_classes[A.cls[2 * i + 1]]],
      lines: [M.lines[A.line[2 * i]], M.lines[A.line[2 * i + 1]]],
      grads: [A.grad.subarray(i * 2 * NF, i * 2 * NF + NF), A.grad.subarray(i * 2 * NF + NF, (i + 1) * 2 * NF)],
      chosen,
    };
  }

  // ------------------------------------------------------------------ depth camera (depth.py, the exact method)
  // Every pixel is a cell of the view (depth.image_edges): in the camera frame (x forward, y left,
  // z up) the cone x > 0, U[j+1] <= y/x <= U[j], WE[i+1] <= z/x <= WE[i]; its depth is the least
  // planar depth x of any obstacle point inside it (depth.exact_depth_image), 0 when the camera
  // is inside an obstacle, Infinity beyond the range.  For a convex primitive the minimiser is
  // among a few candidate points, by how many of the cell's planes are active there: none (the
  // primitive's front point, a box's corners), one (the front point of its cut by a row or
  // column edge plane) or two (where an edge ray enters it); every candidate is a point of the
  // primitive, so the least one that a cell holds is the cell's depth.  As depth._cell_min,
  // candidates are kept by where they lie and folded into the cells at the end: a free point in
  // the cells that hold it, a point on row plane i in rowBest (cells (i-1, j) and (i, j) of the
  // columns j that hold it), on column plane j in colBest (cells (i, j-1), (i, j)), an edge ray's
  // entry in cornerBest (the four cells that meet there).  "Holds" is depth._cell_min's test,
  // with its slope tolerance.  In float64, against depth.py's float32.
  const cam = M.camera, vis = M.visual, EX = M.exact;
  const H = cam.rows, W = cam.cols, NR = H * W, W1 = W + 1, NC = (H + 1) * W1;
  const TOL = EX.slope_tol, TINY = EX.tiny, MINVAL = EX.minval;
  const HA = cam.fov_h_deg * Math.PI / 180, TV = Math.tan(cam.fov_v_deg * Math.PI / 360), DA = HA / W, DW = 2 * TV / H;
  const U = new Float64Array(W1), WE = new Float64Array(H + 1); // image_edges: column edges tan(azimuth), row edges z/x
  for (let j = 0; j <= W; j++) U[j] = Math.tan(HA / 2 - j * HA / W);
  for (let i = 0; i <= H; i++) WE[i] = TV - i * 2 * TV / H;
  const UN = U.map((k) => 1 / Math.sqrt(1 + k * k)), WN = WE.map((k) => 1 / Math.sqrt(1 + k * k)); // 1 / |plane normal|
  const E0 = new Float64Array(NC), E1 = new Float64Array(NC), E2 = new Float64Array(NC); // unit edge rays (1, U[j], WE[i])
  for (let i = 0; i <= H; i++) for (let j = 0; j <= W; j++) {
    const q = i * W1 + j, inv = 1 / Math.sqrt(1 + U[j] * U[j] + WE[i] * WE[i]);
    E0[q] = inv; E1[q] = U[j] * inv; E2[q] = WE[i] * inv;
  }
  const cellBest = new Float64Array(NR), rowBest = new Float64Array((H + 1) * W);
  const colBest = new Float64Array(H * W1), cornerBest = new Float64Array(NC);
  const inCol = (j, x, y) => y <= (U[j] + TOL) * x && y >= (U[j + 1] - TOL) * x;
  const inRow = (i, x, z) => z <= (WE[i] + TOL) * x && z >= (WE[i + 1] - TOL) * x;
  // the band a slope falls in, give or take one (the test above decides)
  const colOf = (slope) => Math.floor((HA / 2 - Math.atan(slope)) / DA);
  const rowOf = (slope) => Math.floor((TV - slope) / DW);
  function addFree(x, y, z) {
    if (!(x > 0)) return;
    const i0 = rowOf(z / x), j0 = colOf(y / x);
    for (let i = Math.max(i0 - 1, 0); i <= Math.min(i0 + 1, H - 1); i++) {
      if (!inRow(i, x, z)) continue;
      for (let j = Math.max(j0 - 1, 0); j <= Math.min(j0 + 1, W - 1); j++) {
        if (inCol(j, x, y) && x < cellBest[i * W + j]) cellBest[i * W + j] = x;
      }
    }
  }
  function addOnRow(i, x, y) { // a point on row plane z = WE[i] x
    if (!(x > 0)) return;
    const j0 = colOf(y / x);
    for (let j = Math.max(j0 - 1, 0); j <= Math.min(j0 + 1, W - 1); j++) {
      if (inCol(j, x, y) && x < rowBest[i * W + j]) rowBest[i * W + j] = x;
    }
  }
  function addOnCol(j, x, z) { // a point on column plane y = U[j] x
    if (!(x > 0)) return;
    const i0 = rowOf(z / x);
    for (let i = Math.max(i0 - 1, 0); i <= Math.min(i0 + 1, H - 1); i++) {
      if (inRow(i, x, z) && x < colBest[i * W1 + j]) colBest[i * W1 + j] = x;
    }
  }
  function addCorner(q, x) { if (x < cornerBest[q]) cornerBest[q] = x; }
  /** Planar depth where edge ray q enters the ball (c, r) (depth._ball_entry): 0 from inside, Infinity if it misses. */
  function ballEntry(q, c0, c1, c2, r) {
    const d0 = E0[q], d1 = E1[q], d2 = E2[q], tc = d0 * c0 + d1 * c1 + d2 * c2;
    const e0 = c0 - tc * d0, e1 = c1 - tc * d1, e2 = c2 - tc * d2, q2 = e0 * e0 + e1 * e1 + e2 * e2;
    if (!(q2 <= r * r)) return Infinity;
    const half = Math.sqrt(r * r - q2);
    return tc + half >= 0 ? Math.max(tc - half, 0) * d0 : Infinity;
  }

  // Candidates of each primitive (depth._sphere_candidates, _capsule_candidates, _box_candidates), camera
  // frame: centre c, local axes ax[k] (ax[3k + i]: component i of axis k), MJCF size; cells
  // [i0, i1] x [j0, j1] bound where the primitive can be, so only their edge planes and edge rays are tried.
  function sphereCandidates(c, ax, size, i0, i1, j0, j1) {
    const r = size[0];
    addFree(c[0] - r, c[1], c[2]);
    // on a plane: the front point of the circle it cuts (the centre's projection, less the circle's radius forward)
    for (let i = i0; i <= i1 + 1; i++) {
      const k = WE[i], n = WN[i], d = (c[2] - k * c[0]) * n, rho2 = r * r - d * d;
      if (rho2 >= 0) addOnRow(i, c[0] + d * k * n - Math.sqrt(rho2) * n, c[1]);
    }
    for (let j = j0; j <= j1 + 1; j++) {
      const k = U[j], n = UN[j], d = (c[1] - k * c[0]) * n, rho2 = r * r - d * d;
      if (rho2 >= 0) addOnCol(j, c[0] + d * k * n - Math.sqrt(rho2) * n, c[2]);
    }
    for (let i = i0; i <= i1 + 1; i++) for (let j = j0; j <= j1 + 1; j++) addCorner(i * W1 + j, ballEntry(i * W1 + j, c[0], c[1], c[2], r));
  }
  function capsuleCandidates(c, ax, size, i0, i1, j0, j1) {
    const r = size[0], h = size[1], a0 = ax[6], a1 = ax[7], a2 = ax[8];
    const A0 = c[0] - h * a0, A1 = c[1] - h * a1, A2 = c[2] - h * a2, B0 = c[0] + h * a0, B1 = c[1] + h * a1, B2 = c[2] + h * a2;
    addFree(A0 - r, A1, A2); addFree(B0 - r, B1, B2); // the end balls' front points
    // On a plane: the disk cut from ball(A + s (B - A), r) is lowest at f(s) = alpha + beta s - gamma sqrt(r^2 - t(s)^2),
    // t(s) = delta + eps s the centre's distance to the plane; its stationary point, clamped to the segment.
    const onPlane = (k, n, Ac, ac) => {
      const delta = (Ac - k * A0) * n, eps = 2 * h * (ac - k * a0) * n, beta = 2 * h * a0 + eps * k * n, gamma = n;
      const tStar = -r * beta * Math.sign(eps) / Math.sqrt(Math.max(beta * beta + gamma * gamma * eps * eps, TINY));
      const s = Math.abs(eps) > TINY ? Math.min(Math.max((tStar - delta) / eps, 0), 1) : (beta > 0 ? 0 : 1);
      const t = delta + eps * s, rho2 = r * r - t * t;
      return rho2 >= 0 ? [A0 + s * 2 * h * a0 + t * k * n - Math.sqrt(rho2) * n, s] : null;
    };
    for (let i = i0; i <= i1 + 1; i++) {
      const p = onPlane(WE[i], WN[i], A2, a2);
      if (p) addOnRow(i, p[0], A1 + p[1] * 2 * h * a1);
    }
    for (let j = j0; j <= j1 + 1; j++) {
      const p = onPlane(U[j], UN[j], A1, a1);
      if (p) addOnCol(j, p[0], A2 + p[1] * 2 * h * a2);
    }
    // edge rays: either end ball, or the round side (the infinite cylinder about A-B, where the entry lies along the segment)
    const o0 = -A0, o1 = -A1, o2 = -A2, oa = o0 * a0 + o1 * a1 + o2 * a2;
    const p0 = o0 - oa * a0, p1 = o1 - oa * a1, p2 = o2 - oa * a2;
    for (let i = i0; i <= i1 + 1; i++) for (let j = j0; j <= j1 + 1; j++) {
      const q = i * W1 + j, d0 = E0[q], d1 = E1[q], d2 = E2[q];
      let best = Math.min(ballEntry(q, A0, A1, A2, r), ballEntry(q, B0, B1, B2, r));
      const da = d0 * a0 + d1 * a1 + d2 * a2, e0 = d0 - da * a0, e1 = d1 - da * a1, e2 = d2 - da * a2;
      const dd = e0 * e0 + e1 * e1 + e2 * e2, safe = Math.max(dd, TINY), tc = -(p0 * e0 + p1 * e1 + p2 * e2) / safe;
      const f0 = p0 + tc * e0, f1 = p1 + tc * e1, f2 = p2 + tc * e2, q2 = f0 * f0 + f1 * f1 + f2 * f2;
      const half = Math.sqrt(Math.max(r * r - q2, 0) / safe), entry = Math.max(tc - half, 0), along = oa + entry * da;
      if (dd > TINY && q2 <= r * r && tc + half >= 0 && along >= 0 && along <= 2 * h) best = Math.min(best, entry * d0);
      addCorner(q, best);
    }
  }
  const S1 = [-1, -1, 1, 1], S2 = [-1, 1, -1, 1];
  function boxCandidates(c, ax, size, i0, i1, j0, j1) {
    const hf = [0, 1, 2].map((k) => [0, 1, 2].map((i) => size[k] * ax[3 * k + i])); // hf[k][i]: half-axis k
    for (let s = 0; s < 8; s++) { // the corners
      const g0 = s & 1 ? 1 : -1, g1 = s & 2 ? 1 : -1, g2 = s & 4 ? 1 : -1;
      addFree(c[0] + g0 * hf[0][0] + g1 * hf[1][0] + g2 * hf[2][0], c[1] + g0 * hf[0][1] + g1 * hf[1][1] + g2 * hf[2][1],
        c[2] + g0 * hf[0][2] + g1 * hf[1][2] + g2 * hf[2][2]);
    }
    // on a plane (value v[comp] - k v[0], zero on it): where each of the 12 box edges crosses it
    const crossings = (k, comp, add) => {
      const f = (v) => v[comp] - k * v[0], fc = f(c), fh = [f(hf[0]), f(hf[1]), f(hf[2])], other = 3 - comp;
      for (let e = 0; e < 3; e++) { // the 4 edges along axis e: c + s1 hf[a] + s2 hf[b] + mu hf[e], |mu| <= 1
        if (!(Math.abs(fh[e]) > TINY)) continue; // parallel to the plane
        const a = e === 0 ? 1 : 0, b = e === 2 ? 1 : 2;
        for (let t = 0; t < 4; t++) {
          const mu = -(fc + S1[t] * fh[a] + S2[t] * fh[b]) / fh[e];
          if (!(Math.abs(mu) <= 1)) continue;
          add(c[0] + S1[t] * hf[a][0] + S2[t] * hf[b][0] + mu * hf[e][0], c[other] + S1[t] * hf[a][other] + S2[t] * hf[b][other] + mu * hf[e][other]);
        }
      }
    };
    for (let i = i0; i <= i1 + 1; i++) crossings(WE[i], 2, (x, y) => addOnRow(i, x, y));
    for (let j = j0; j <= j1 + 1; j++) crossings(U[j], 1, (x, z) => addOnCol(j, x, z));
    // edge rays (1, u, w): slab test in the box frame, whose ray parameter is x itself
    const o = [0, 1, 2].map((k) => -(ax[3 * k] * c[0] + ax[3 * k + 1] * c[1] + ax[3 * k + 2] * c[2]));
    for (let i = i0; i <= i1 + 1; i++) for (let j = j0; j <= j1 + 1; j++) {
      let tn = -Infinity, tf = Infinity;
      for (let k = 0; k < 3; k++) {
        const v = ax[3 * k] + U[j] * ax[3 * k + 1] + WE[i] * ax[3 * k + 2], inv = 1 / (Math.abs(v) < MINVAL ? MINVAL : v);
        const t1 = (-size[k] - o[k]) * inv, t2 = (size[k] - o[k]) * inv;
        tn = Math.max(tn, Math.min(t1, t2)); tf = Math.min(tf, Math.max(t1, t2));
      }
      const entry = Math.max(tn, 0);
      if (tf >= entry) addCorner(i * W1 + j, entry);
    }
  }
  const CANDIDATES = [boxCandidates, capsuleCandidates, sphereCandidates]; // by geom_kind
  const NG = A.geom_kind.length;

  /** Exact planar depth image (H * W, row-major), metres, Infinity where nothing is within range. */
  function renderDepth(x, y, yaw) {
    const cs = Math.cos(yaw), sn = Math.sin(yaw);
    const cx = x + cam.forward_offset * cs, cy = y + cam.forward_offset * sn, cz = C.altitude;
    const frame = (v0, v1, v2) => [v0 * cs + v1 * sn, v1 * cs - v0 * sn, v2]; // world -> camera (yaw only)
    cellBest.fill(Infinity); rowBest.fill(Infinity); colBest.fill(Infinity); cornerBest.fill(Infinity);
    const ax = new Float64Array(9);
    for (let g = 0; g < NG; g++) {
      // culling: only geoms whose bounding sphere comes within the camera's horizontal reach ...
      const gx = A.geom_pos[3 * g], gy = A.geom_pos[3 * g + 1], gz = A.geom_pos[3 * g + 2];
      if (Math.hypot(gx - cx, gy - cy) - A.geom_radius[g] > cam.horizontal_reach + 1) continue;
      const kind = A.geom_kind[g], m = A.geom_mat.subarray(9 * g, 9 * g + 9), size = A.geom_size.subarray(3 * g, 3 * g + 3);
      const c = frame(gx - cx, gy - cy, gz - cz);
      for (let k = 0; k < 3; k++) { const a = frame(m[k], m[3 + k], m[6 + k]); ax[3 * k] = a[0]; ax[3 * k + 1] = a[1]; ax[3 * k + 2] = a[2]; }
      // ... and whose camera-frame bounding box lies in front, within range and in view: its cells, give or take one
      const ext = [0, 1, 2].map((i) => kind === 0 ? size[0] * Math.abs(ax[i]) + size[1] * Math.abs(ax[3 + i]) + size[2] * Math.abs(ax[6 + i])
        : kind === 1 ? size[1] * Math.abs(ax[6 + i]) + size[0] : size[0]);
      const lo = [c[0] - ext[0], c[1] - ext[1], c[2] - ext[2]], hi = [c[0] + ext[0], c[1] + ext[1], c[2] + ext[2]];
      if (!(hi[0] > 0) || lo[0] > C.depth_range) continue;
      let i0 = 0, i1 = H - 1, j0 = 0, j1 = W - 1;
      if (lo[0] > 0) { // least and greatest slope over the box, for x in [lo, hi] > 0
        j0 = Math.max(colOf(hi[1] / (hi[1] >= 0 ? lo[0] : hi[0])) - 1, 0); j1 = Math.min(colOf(lo[1] / (lo[1] >= 0 ? hi[0] : lo[0])) + 1, W - 1);
        i0 = Math.max(rowOf(hi[2] / (hi[2] >= 0 ? lo[0] : hi[0])) - 1, 0); i1 = Math.min(rowOf(lo[2] / (lo[2] >= 0 ? hi[0] : lo[0])) + 1, H - 1);
        if (j0 > j1 || i0 > i1) continue; // out of view
      }
      CANDIDATES[kind](c, ax, size, i0, i1, j0, j1);
    }
    const out = new Float64Array(NR);
    for (let i = 0; i < H; i++) for (let j = 0; j < W; j++) {
      const q = i * W1 + j;
      const d = Math.min(cellBest[i * W + j], rowBest[i * W + j], rowBest[(i + 1) * W + j], colBest[i * W1 + j], colBest[i * W1 + j + 1],
        cornerBest[q], cornerBest[q + 1], cornerBest[q + W1], cornerBest[q + W1 + 1]);
      out[i * W + j] = d <= C.depth_range ? Math.max(d, 0) : Infinity;
    }
    return out;
  }

  // ------------------------------------------------------------------ visual explanation (visual.py)
  function seedPixel(img, row, col, value) {
    if (!(value > 0)) return -1;
    const target = C.depth_range * (1 - value);
    const rh = H / C.grid_rows, cw = W / C.grid_cols, r0 = (row - 1) * rh, c0 = (col - 1) * cw;
    let best = -1, err = Infinity;
    for (let i = r0; i < r0 + rh; i++) for (let j = c0; j < c0 + cw; j++) {
      const e = Math.abs(img[i * W + j] - target);
      if (e < err) { err = e; best = i * W + j; }
    }
    return err <= vis.match_tol ? best : -1;
  }
  function floodFill(img, seed) {
    const mask = new Uint8Array(NR);
    if (seed < 0 || !isFinite(img[seed])) return mask;
    const queue = new Int32Array(NR); let head = 0, tail = 0;
    mask[seed] = 1; queue[tail++] = seed;
    while (head < tail) {
      const p = queue[head++], i = (p / W) | 0, j = p % W, d = img[p], tol = vis.abs_tol + vis.rel_tol * d;
      const nb = [i > 0 ? p - W : -1, i < H - 1 ? p + W : -1, j > 0 ? p - 1 : -1, j < W - 1 ? p + 1 : -1];
      for (const q of nb) {
        if (q < 0 || mask[q]) continue;
        const nd = img[q];
        if (isFinite(nd) && Math.abs(nd - d) <= tol) { mask[q] = 1; queue[tail++] = q; }
      }
    }
    return mask;
  }
  /** Flood-filled masks of the window's chosen depth features that mark obstacles at step s. */
  function masksFor(img, values, win) {
    const out = new Map();
    if (!win) return out;
    for (const i of new Set([...win.chosen[0], ...win.chosen[1]])) {
      if (i >= C.grid_rows * C.grid_cols || !(values[i] >= C.obstacle_min_value)) continue;  // explain.text.is_obstacle
      const seed = seedPixel(img, Math.floor(i / C.grid_cols) + 1, (i % C.grid_cols) + 1, values[i]);
      if (seed >= 0) out.set(i, floodFill(img, seed));
    }
    return out;
  }
  const imageCache = new Map();
  function depthImage(k, s) {
    const key = k * 100000 + s;
    if (!imageCache.has(key)) {
      if (imageCache.size > 256) imageCache.delete(imageCache.keys().next().value);
      const [x, y, yaw] = pose(k, s);
      imageCache.set(key, renderDepth(x, y, yaw));
    }
    return imageCache.get(key);
  }

  // ------------------------------------------------------------------ header, table, top view
  const short = (n) => n.startsWith("Depth_") ? "D" + n.slice(6) : ({ "2D Distance": "Dist", "Relative Yaw": "RelYaw", "Velocity": "Vel", "Yaw Rate": "YawRate" }[n] || n);
  const esc = (t) => String(t).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));
  $("title").textContent = `Flight report: ${M.scene_label}`;
  const prov = [
    ["scene", M.scene_label], ["scene seed", M.scene_seed_text], ["evaluation seed", M.seed],
    ["episodes", EPS.length], ["policy", M.checkpoint_name],
    ["policy SHA-256", `<code title="${esc(M.checkpoint_sha256)}">${esc(M.checkpoint_sha256.slice(0, 16))}</code>`],
    ["policy trained at", `<code>${esc(M.policy_commit)}</code>`], ["report code", `<code>${esc(M.commit)}</code>`],
    ["attribution", M.method], ["window", `${WS} steps`],
  ];
  $("prov").innerHTML = prov.map(([k, v]) => `<span>${esc(k)}: <b>${typeof v === "string" && v.startsWith("<") ? v : esc(v)}</b></span>`).join("");
  const T = M.table;
  $("table1").innerHTML = "<tr><th>Environment</th><th>Success</th><th>Fail: Obstacle</th><th>Fail: Time-limit</th><th>Fail: Out of bounds</th><th>Success Rate</th></tr>" +
    `<tr><td>${esc(M.scene_label)}</td><td>${T.counts.success}</td><td>${T.counts.crash}</td><td>${T.counts.time_limit}</td><td>${T.counts.out_of_bounds}</td><td>${(100 * T.success_rate).toFixed(1)}%</td></tr>`;

  const SVGNS = "http://www.w3.org/2000/svg", svg = $("topview"), lim = C.workspace_half + 10;
  svg.setAttribute("viewBox", `${-lim} ${-lim} ${2 * lim} ${2 * lim}`);
  const world = document.createElementNS(SVGNS, "g");
  world.setAttribute("transform", "scale(1,-1)"); // y up, as the top view of eval.py
  svg.appendChild(world);
  const el = (tag, attrs, parent = world) => {
    const e = document.createElementNS(SVGNS, tag);
    for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
    parent.appendChild(e); return e;
  };
  const fp = [];
  for (const f of M.footprints) {
    if (f.poly) fp.push(`<polygon points="${f.poly.map((p) => p.join(",")).join(" ")}" fill="${f.fill}" fill-opacity="0.8"/>`);
    else fp.push(`<circle cx="${f.circle[0]}" cy="${f.circle[1]}" r="${f.r}" fill="${f.fill}" fill-opacity="0.8"/>`);
  }
  const obstaclesG = el("g", {}); obstaclesG.innerHTML = fp.join("");
  el("rect", { x: -C.workspace_half, y: -C.workspace_half, width: 2 * C.workspace_half, height: 2 * C.workspace_half,
    fill: "none", stroke: "#000", "stroke-dasharray": "4 3", "stroke-width": 1, "vector-effect": "non-scaling-stroke" });
  const trajG = el("g", {}), hitG = el("g", {});
  const lines = [], points = [];
  for (const e of EPS) {
    const pts = [];
    for (let s = 0; s <= e.length; s++) { const [x, y] = pose(e.k, s); pts.push(x.toFixed(2) + "," + y.toFixed(2)); }
    points.push(pts.join(" "));
    const colour = M.outcome_colours[e.outcome] || "#000";
    lines.push(el("polyline", { class: "traj", points: points[e.k], stroke: colour }, trajG));
    el("circle", { cx: e.goal[0], cy: e.goal[1], r: 1.6, fill: colour }, trajG);
    const hit = el("polyline", { class: "hit", points: points[e.k], "data-episode": e.k }, hitG);
    const title = document.createElementNS(SVGNS, "title");
    title.textContent = `episode ${e.k}: ${e.outcome.replace("_", " ")}, ${e.length} steps`;
    hit.appendChild(title);
  }
  el("circle", { cx: 0, cy: 0, r: 2.2, fill: "#000" });
  const openHalo = el("polyline", { class: "halo", points: "" });
  const openLine = el("polyline", { class: "traj open", points: "" });
  const marker = el("g", {});
  el("circle", { r: 3.2, fill: "#fff", stroke: "#000", "stroke-width": 1.5, "vector-effect": "non-scaling-stroke" }, marker);
  el("line", { x1: 0, y1: 0, x2: 9, y2: 0, stroke: "#000", "stroke-width": 2, "vector-effect": "non-scaling-stroke" }, marker);
  hitG.addEventListener("click", (ev) => { const k = ev.target.getAttribute("data-episode"); if (k !== null) setEpisode(+k, 0); });
  $("legend").innerHTML = '<span><i style="background:#111;height:4px"></i>open flight</span>' + ["success", "crash", "time_limit", "out_of_bounds"].map((o) =>
    `<span><i style="background:${M.outcome_colours[o]}"></i>${o.replace("_", " ")} (${T.counts[o]})</span>`).join("") +
    '<span><i style="background:#000;height:8px;width:8px;border-radius:4px"></i>start</span><span>dots: goals</span>';
  $("episode").innerHTML = EPS.map((e) => `<option value="${e.k}">${e.k}: ${e.outcome.replace("_", " ")}, ${e.length} steps</option>`).join("");
  $("episode").addEventListener("change", (ev) => setEpisode(+ev.target.value, 0));

  // ------------------------------------------------------------------ the open episode
  const state = { k: -1, s: 0, timer: null };
  const gridCells = [];
  $("grid-size").textContent = `${C.grid_rows}x${C.grid_cols}`;
  for (let r = 0; r < C.grid_rows; r++) {
    const tr = $("grid").insertRow();
    for (let c = 0; c < C.grid_cols; c++) gridCells.push(tr.insertCell());
  }
  const scrub = $("scrubber");
  scrub.addEventListener("input", () => setStep(+scrub.value));
  $("prev").addEventListener("click", () => setStep(state.s - 1));
  $("next").addEventListener("click", () => setStep(state.s + 1));
  $("play").addEventListener("click", togglePlay);
  document.addEventListener("keydown", (ev) => {
    if (ev.target.tagName === "INPUT" || ev.target.tagName === "SELECT") return;
    if (ev.key === "ArrowLeft") setStep(state.s - 1);
    else if (ev.key === "ArrowRight") setStep(state.s + 1);
    else if (ev.key === " ") { ev.preventDefault(); togglePlay(); }
  });
  function togglePlay() {
    if (state.timer) { clearInterval(state.timer); state.timer = null; $("play").textContent = "Play"; return; }
    if (state.s >= EPS[state.k].length - 1) setStep(0);
    $("play").textContent = "Pause";
    state.timer = setInterval(() => { if (state.s >= EPS[state.k].length - 1) togglePlay(); else setStep(state.s + 1); }, 100);
  }
  const tl = $("timeline");
  const stepFromX = (ev) => { const b = tl.getBoundingClientRect(); return Math.round((ev.clientX - b.left) / b.width * (EPS[state.k].length - 1)); };
  let dragging = false;
  tl.addEventListener("pointerdown", (ev) => { dragging = true; tl.setPointerCapture(ev.pointerId); setStep(stepFromX(ev)); });
  tl.addEventListener("pointermove", (ev) => { if (dragging) setStep(stepFromX(ev)); });
  tl.addEventListener("pointerup", () => { dragging = false; });

  const CLASS_COLOURS = { "Rapid Increase": "#1b5e20", "Gradual Increase": "#81c784", "Gradual Decrease": "#ef9a9a", "Rapid Decrease": "#b71c1c",
    "Rapid Turn to Left": "#4a148c", "Gradual Turn to Left": "#ce93d8", "Gradual Turn to Right": "#ffcc80", "Rapid Turn to Right": "#e65100",
    "Held": "#b0bec5" };
  const timelineBase = document.createElement("canvas"); // the episode's curves and bands, drawn once
  timelineBase.width = tl.width; timelineBase.height = tl.height;
  function drawTimelineBase(k) {
    const e = EPS[k], ctx = timelineBase.getContext("2d"), w = tl.width, h = tl.height;
    ctx.clearRect(0, 0, w, h);
    const xs = (s) => (e.length > 1 ? s / (e.length - 1) : 0) * (w - 1);
    for (let win = 0; win < e.windows; win++) { // class bands: one column per window start
      const d = windowData(k, win);
      for (let a = 0; a < 2; a++) {
        const col = CLASS_COLOURS[d.classes[a]];
        if (!col) continue;
        ctx.fillStyle = col; ctx.fillRect(xs(win), a === 0 ? 0 : h - 8, Math.max(w / e.length, 1), 8);
      }
    }
    ctx.strokeStyle = "#ddd"; ctx.beginPath(); ctx.moveTo(0, h * 0.5); ctx.lineTo(w, h * 0.5); ctx.moveTo(0, h * 0.75); ctx.lineTo(w, h * 0.75); ctx.stroke();
    const plot = (f, lo, hi, y0, y1, colour) => {
      ctx.strokeStyle = colour; ctx.lineWidth = 1.5; ctx.beginPath();
      for (let s = 0; s < e.length; s++) {
        const v = (f(actAt(k, s)) - lo) / (hi - lo), y = y1 - v * (y1 - y0);
        s ? ctx.lineTo(xs(s), y) : ctx.moveTo(xs(s), y);
      }
      ctx.stroke();
    };
    plot((a) => vCmd(a[0]), 0, C.v_max, 10, h * 0.5 - 2, "#1565c0");
    plot((a) => yawCmdDeg(a[1]), -80, 80, h * 0.5 + 2, h - 10, "#6a1b9a");
    ctx.fillStyle = "#5f6b76"; ctx.font = "11px sans-serif";
    ctx.fillText(`velocity command, 0-${C.v_max} m/s`, 4, 22); ctx.fillText("yaw-rate command, -80..80 deg/s (up = right)", 4, h * 0.5 + 13);
  }
  function drawTimelineCursor() {
    const e = EPS[state.k], ctx = tl.getContext("2d"), w = tl.width, h = tl.height;
    ctx.clearRect(0, 0, w, h); ctx.drawImage(timelineBase, 0, 0);
    const x = (e.length > 1 ? state.s / (e.length - 1) : 0) * (w - 1), win = windowOf(state.k, state.s);
    if (win >= 0) {
      const x1 = (e.length > 1 ? (win + WS - 1) / (e.length - 1) : 0) * (w - 1);
      ctx.fillStyle = "rgba(0,0,0,0.08)"; ctx.fillRect((win / Math.max(e.length - 1, 1)) * (w - 1), 0, Math.max(x1 - (win / Math.max(e.length - 1, 1)) * (w - 1), 2), h);
    }
    ctx.strokeStyle = "#000"; ctx.lineWidth = 2; ctx.beginPath(); ctx.moveTo(x, 0); ctx.lineTo(x, h); ctx.stroke();
  }

  function setEpisode(k, s) {
    if (!(k >= 0 && k < EPS.length)) return;
    if (state.timer) togglePlay();
    state.k = k;
    const e = EPS[k];
    lines.forEach((l, i) => l.setAttribute("opacity", i === k ? "0" : ""));
    openLine.setAttribute("points", points[k]);
    openHalo.setAttribute("points", points[k]);
    openLine.setAttribute("stroke", "#111");
    $("episode").value = String(k);
    $("ep-title").textContent = `Episode ${k}: ${e.outcome.replace("_", " ")} after ${e.length} steps (${(e.length / 10).toFixed(1)} s), goal at (${e.goal[0].toFixed(1)}, ${e.goal[1].toFixed(1)}) m`;
    scrub.max = String(Math.max(e.length - 1, 0));
    drawTimelineBase(k);
    setStep(s || 0);
  }

  const depthCanvas = $("depth"), small = document.createElement("canvas");
  small.width = W; small.height = H;
  function drawDepth(img, masks) {
    const sctx = small.getContext("2d"), im = sctx.createImageData(W, H), px = im.data;
    const union = new Uint8Array(NR);
    for (const m of masks.values()) for (let p = 0; p < NR; p++) union[p] |= m[p];
    for (let p = 0; p < NR; p++) {
      const d = img[p];
      let r, g, b;
      if (!isFinite(d)) { r = 0.62 * 255; g = 0.79 * 255; b = 0.88 * 255; }
      else if (union[p]) { const t = Math.round(Math.min(Math.max(d / C.depth_range, 0), 1) * 255); r = M.turbo_r[3 * t]; g = M.turbo_r[3 * t + 1]; b = M.turbo_r[3 * t + 2]; }
      else { r = g = b = Math.min(Math.max(d / (C.depth_range * 1.3), 0), 1) * 255; }
      px[4 * p] = r; px[4 * p + 1] = g; px[4 * p + 2] = b; px[4 * p + 3] = 255;
    }
    sctx.putImageData(im, 0, 0);
    const ctx = depthCanvas.getContext("2d"), cw = depthCanvas.width, ch = depthCanvas.height;
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(small, 0, 0, cw, ch);
    // the depth grid (visual.py draws it into the pixels; here thin lines at the display size)
    ctx.strokeStyle = "#000"; ctx.lineWidth = 1; ctx.setLineDash([5, 3]); ctx.beginPath();
    for (let k = 1; k < C.grid_cols; k++) { const x = Math.round(k * cw / C.grid_cols) + 0.5; ctx.moveTo(x, 0); ctx.lineTo(x, ch); }
    for (let k = 1; k < C.grid_rows; k++) { const y = Math.round(k * ch / C.grid_rows) + 0.5; ctx.moveTo(0, y); ctx.lineTo(cw, y); }
    ctx.stroke(); ctx.setLineDash([]);
    ctx.font = "bold 13px sans-serif"; ctx.textAlign = "center"; ctx.textBaseline = "middle";
    for (const i of masks.keys()) {
      const r = Math.floor(i / C.grid_cols) + 1, c = (i % C.grid_cols) + 1, x = (c - 0.5) * cw / C.grid_cols, y = (r - 0.5) * ch / C.grid_rows;
      const label = `Grid (${r},${c})`, tw = ctx.measureText(label).width;
      ctx.fillStyle = "rgba(255,255,255,0.7)"; ctx.fillRect(x - tw / 2 - 3, y - 9, tw + 6, 18);
      ctx.fillStyle = "#000"; ctx.fillText(label, x, y);
    }
  }
  function drawBars(canvas, grads, chosen, title) {
    const ctx = canvas.getContext("2d"), w = canvas.width, h = canvas.height;
    ctx.clearRect(0, 0, w, h);
    ctx.fillStyle = "#1d2329"; ctx.font = "12px sans-serif"; ctx.textAlign = "left"; ctx.textBaseline = "alphabetic";
    ctx.fillText(title, 6, 14);
    if (!grads) return;
    let top = 1e-12; for (const g of grads) top = Math.max(top, Math.abs(g));
    const left = 50, bw = (w - left - 6) / NF, zero = 20 + (h - 58) / 2, scale = (h - 58) / 2 / top;
    ctx.fillStyle = "#5f6b76"; ctx.textAlign = "right"; ctx.font = "10px sans-serif";
    ctx.fillText(top.toPrecision(2), left - 4, 24); ctx.fillText((-top).toPrecision(2), left - 4, h - 38);
    const picked = new Set(chosen);
    for (let i = 0; i < NF; i++) {
      const g = grads[i], x = left + i * bw;
      ctx.fillStyle = picked.has(i) ? "#d32f2f" : (g >= 0 ? "#1565c0" : "#90a4ae");
      ctx.fillRect(x + 1, g >= 0 ? zero - g * scale : zero, bw - 2, Math.abs(g) * scale);
      ctx.save(); ctx.translate(x + bw / 2, h - 34); ctx.rotate(-Math.PI / 4);
      ctx.fillStyle = picked.has(i) ? "#d32f2f" : "#1d2329"; ctx.textAlign = "right"; ctx.fillText(short(M.feature_names[i]), 0, 4); ctx.restore();
    }
    ctx.strokeStyle = "#000"; ctx.lineWidth = 1; ctx.beginPath(); ctx.moveTo(left, zero); ctx.lineTo(w - 6, zero); ctx.stroke();
  }

  function setStep(s) {
    const k = state.k, e = EPS[k];
    s = Math.max(0, Math.min(e.length - 1, Math.round(s) || 0));
    state.s = s;
    scrub.value = String(s);
    $("step-label").textContent = `step ${s} / ${e.length - 1}  (t = ${(s / 10).toFixed(1)} s)`;
    const [x, y, yaw] = pose(k, s);
    marker.setAttribute("transform", `translate(${x},${y}) rotate(${yaw * 180 / Math.PI})`);
    const values = obsAt(k, s), a = actAt(k, s), win = windowData(k, windowOf(k, s));
    // depth grid
    for (let i = 0; i < gridCells.length; i++) {
      const f = values[i], td = gridCells[i];
      if (f > 0) { const d = C.depth_range * (1 - f), g = Math.round(Math.min(d / (C.depth_range * 1.3), 1) * 255); td.style.background = `rgb(${g},${g},${g})`; td.style.color = g < 110 ? "#fff" : "#000"; td.textContent = d.toFixed(1) + " m"; }
      else { td.style.background = "#9ecae1"; td.style.color = "#000"; td.textContent = "vacant"; }
      td.title = `${M.feature_names[i]} = ${f.toFixed(4)}`;
      td.className = (win && win.chosen[0].includes(i) ? "chosen-v " : "") + (win && win.chosen[1].includes(i) ? "chosen-y" : "");
    }
    // actions and state
    const yc = yawCmdDeg(a[1]);
    $("actions").innerHTML = [
      ["velocity command", `${vCmd(a[0]).toFixed(2)} m/s  (a0 = ${a[0].toFixed(3)})`],
      ["yaw-rate command", `${yc >= 0 ? "+" : ""}${yc.toFixed(1)} deg/s ${Math.abs(yc) < 0.05 ? "" : yc > 0 ? "(right)" : "(left)"}  (a1 = ${a[1].toFixed(3)})`],
      ["2D distance to goal", `${(values[NF - 4] * C.goal_distance).toFixed(1)} m`],
      ["relative yaw", `${(values[NF - 3] * 180).toFixed(1)} deg ${values[NF - 3] > 0 ? "(goal to the right)" : values[NF - 3] < 0 ? "(goal to the left)" : ""}`],
      ["speed", `${(values[NF - 2] * C.v_max).toFixed(2)} m/s`],
      ["yaw rate", `${(values[NF - 1] * C.omega_max * 180 / Math.PI).toFixed(1)} deg/s`],
      ["position", `(${x.toFixed(1)}, ${y.toFixed(1)}) m, heading ${(yaw * 180 / Math.PI).toFixed(1)} deg`],
    ].map(([k2, v]) => `<span>${k2}</span><span class="mono">${esc(v)}</span>`).join("");
    // window text and contribution bars
    if (win) {
      $("window-title").textContent = `Window: steps ${win.start} to ${win.end} (0.5 s) - Velocity: ${win.classes[0]}, Yaw rate: ${win.classes[1]}`;
      $("text").textContent = win.lines.join("\n");
    } else {
      $("window-title").textContent = "Window"; $("text").textContent = `the flight is shorter than a window (${WS} steps)`;
    }
    for (let i = 0; i < 2; i++) drawBars($(`bars-${i}`), win && win.grads[i], win ? win.chosen[i] : [], `${M.action_names[i]} action${win ? ": " + win.classes[i] : ""}`);
    // depth image
    const img = depthImage(k, s), masks = masksFor(img, values, win);
    drawDepth(img, masks);
    $("depth-title").textContent = `Re-rendered depth image at step ${s}, flood-filled obstacles (IV-B)` + (masks.size ? `: ${[...masks.keys()].map((i) => M.feature_names[i]).join(", ")}` : "");
    drawTimelineCursor();
    if (history.replaceState) history.replaceState(null, "", `#episode=${k}&step=${s}`);
  }

  // ------------------------------------------------------------------ start
  const hash = new URLSearchParams(location.hash.slice(1));
  const k0 = hash.has("episode") ? +hash.get("episode") : M.open_episode;
  setEpisode(k0 >= 0 && k0 < EPS.length ? k0 : M.open_episode, hash.has("step") ? +hash.get("step") : 0);
  const tReady = performance.now();
  window.xuavReport = {
    state: () => ({ episode: state.k, step: state.s, window: windowOf(state.k, state.s), text: $("text").textContent }),
    setEpisode, setStep,
    depthImage: (k, s) => Array.from(depthImage(k, s), (d) => (isFinite(d) ? d : -1)),
    depthAt: (x, y, yaw) => Array.from(renderDepth(x, y, yaw), (d) => (isFinite(d) ? d : -1)),
    masks: (k, s) => { const m = masksFor(depthImage(k, s), obsAt(k, s), windowData(k, windowOf(k, s))); return Object.fromEntries([...m].map(([i, v]) => [i, v.reduce((a, b) => a + b, 0)])); },
    timings: { decode_ms: tDecoded - T0, ready_ms: tReady - T0 },
  };
  document.body.dataset.ready = "1";
})().catch((err) => {
  console.error(err);
  const box = document.getElementById("error");
  box.style.display = "block"; box.textContent = "The report could not be drawn: " + err;
});

async function decodeBlob(b64, index) {
  const bytes = typeof Uint8Array.fromBase64 === "function" ? Uint8Array.fromBase64(b64.trim()) : (() => {
    const bin = atob(b64.trim()), out = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out;
  })();
  const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
  const buf = await new Response(stream).arrayBuffer();
  const types = { f4: Float32Array, f8: Float64Array, i4: Int32Array, i1: Int8Array, u1: Uint8Array, u2: Uint16Array, u4: Uint32Array };
  const out = {};
  for (const [name, d] of Object.entries(index)) {
    const n = d.shape.reduce((a, b) => a * b, 1);
    out[name] = new types[d.dtype](buf, d.offset, n);
  }
  return out;
}
