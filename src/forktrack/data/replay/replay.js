// forktrack replay: plain JavaScript on two canvases, no library, no request.
// Data (see forktrack/report/replay_data.py): positions in cm, sigmas and errors in mm, rho in
// thousandths, cycle stamps in ms; series sampled at t_k = t0 + k / hz.
// Static layers (floor plan, truth path; the error curves) are drawn once into offscreen canvases;
// a frame copies them and draws only what moves.
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("replay-data").textContent);
  const dpr = window.devicePixelRatio || 1;
  const CHI2_95 = 5.991; // chi-square, 2 dof, 95 %
  const TRAIL_S = 5;
  const MAP_W = 640, MAP_MAX_H = 560, MARGIN = 24, PLOT_H = 170;
  const t1 = D.t0 + (D.frames - 1) / D.hz;
  const hasTruth = D.truth !== null;
  const state = { t: D.t0, playing: false, speed: 1, wall: null, rendered: 0 };
  const show = { truth: hasTruth, ranges: D.cycles !== null, trails: true };
  D.configs.forEach((c) => { show[c.name] = true; });

  // ---- world -> pixel (y up in the world, down on the canvas) ------------------------------
  const [xmin, xmax, ymin, ymax] = D.bounds;
  let scale = (MAP_W - 2 * MARGIN) / (xmax - xmin);
  if ((ymax - ymin) * scale + 2 * MARGIN > MAP_MAX_H) scale = (MAP_MAX_H - 2 * MARGIN) / (ymax - ymin);
  const mapH = Math.round((ymax - ymin) * scale + 2 * MARGIN);
  const T = { scale: scale, ox: (MAP_W - (xmax - xmin) * scale) / 2, oy: MARGIN, xmin: xmin, ymax: ymax };
  const px = (x) => T.ox + (x - T.xmin) * T.scale;
  const py = (y) => T.oy + (T.ymax - y) * T.scale;

  function sized(canvas, w, h) {
    canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr);
    canvas.style.width = w + "px"; canvas.style.height = h + "px";
    const ctx = canvas.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    return ctx;
  }
  const map = document.getElementById("map"), plot = document.getElementById("plot");
  const mctx = sized(map, MAP_W, mapH), pctx = sized(plot, MAP_W, PLOT_H);
  const mapLayer = document.createElement("canvas"), plotLayer = document.createElement("canvas");

  // ---- series helpers -----------------------------------------------------------------------
  const frameOf = (t) => Math.min(Math.max((t - D.t0) * D.hz, 0), D.frames - 1);
  function truthAt(t) { // linear interpolation between frames [m]
    const f = frameOf(t), i = Math.floor(f), j = Math.min(i + 1, D.frames - 1), a = f - i;
    const X = D.truth.x, Y = D.truth.y;
    if (X[i] === null || X[j] === null) return null;
    return [(X[i] + a * (X[j] - X[i])) / 100, (Y[i] + a * (Y[j] - Y[i])) / 100];
  }
  function heldIndex(t) { return Math.floor(frameOf(t) + 1e-6); }
  function estimateAt(c, t) {
    const i = heldIndex(t);
    return c.x[i] === null ? null : [c.x[i] / 100, c.y[i] / 100, i];
  }
  function cycleAt(t) { // last cycle with stamp <= t, or -1
    if (D.cycles === null) return -1;
    const ms = t * 1000 + 1e-6, s = D.cycles.t_ms;
    let lo = 0, hi = s.length - 1, k = -1;
    while (lo <= hi) { const m = (lo + hi) >> 1; if (s[m] <= ms) { k = m; lo = m + 1; } else hi = m - 1; }
    return k;
  }
  function linkOf(j, k) { // link class of anchor j in cycle k (-1 unknown)
    if (k < 0) return -1;
    const ch = D.cycles.cls[j][k];
    return ch === "-" ? -1 : ch.charCodeAt(0) - 48;
  }
  const linkColour = (c) => (c >= 0 ? D.link_colours[c] : D.unknown_colour);
  function errorAt(c, i) {
    if (c.err) return c.err[i] === null ? null : c.err[i] / 1000;
    if (c.sx && c.sx[i] !== null) return Math.hypot(c.sx[i], c.sy[i]) / 1000;
    return null;
  }

  // ---- static layers --------------------------------------------------------------------------
  function poly(ctx, flat) {
    ctx.beginPath();
    for (let k = 0; k < flat.length; k += 2) ctx.lineTo(px(flat[k] / 100), py(flat[k + 1] / 100));
    ctx.closePath();
  }
  function drawMapLayer() {
    const ctx = sized(mapLayer, MAP_W, mapH);
    ctx.fillStyle = "#ffffff"; ctx.fillRect(0, 0, MAP_W, mapH);
    ctx.strokeStyle = "#eeeeee"; ctx.lineWidth = 1; // 1 m grid
    for (let x = Math.ceil(xmin); x <= xmax; x++) { ctx.beginPath(); ctx.moveTo(px(x), py(ymin)); ctx.lineTo(px(x), py(ymax)); ctx.stroke(); }
    for (let y = Math.ceil(ymin); y <= ymax; y++) { ctx.beginPath(); ctx.moveTo(px(xmin), py(y)); ctx.lineTo(px(xmax), py(y)); ctx.stroke(); }
    for (const z of D.zones) {
      ctx.fillStyle = "rgba(120, 160, 220, 0.18)"; ctx.strokeStyle = "rgba(80, 120, 200, 0.6)";
      ctx.setLineDash([4, 3]);
      ctx.fillRect(px(z[0] / 100), py(z[3] / 100), (z[2] - z[0]) / 100 * T.scale, (z[3] - z[1]) / 100 * T.scale);
      ctx.strokeRect(px(z[0] / 100), py(z[3] / 100), (z[2] - z[0]) / 100 * T.scale, (z[3] - z[1]) / 100 * T.scale);
      ctx.setLineDash([]);
      ctx.fillStyle = "#3a5a9a"; ctx.font = "11px sans-serif";
      ctx.fillText("flow quality " + z[4], px(z[0] / 100) + 3, py(z[3] / 100) + 12);
    }
    for (const b of D.boxes) { poly(ctx, b); ctx.fillStyle = "#c8a97e"; ctx.fill(); ctx.strokeStyle = "#8a6d45"; ctx.stroke(); }
    for (const w of D.walls) { poly(ctx, w); ctx.fillStyle = "#4d4d4d"; ctx.fill(); }
    if (hasTruth) {
      ctx.strokeStyle = "#c4c4c4"; ctx.lineWidth = 1.5; ctx.beginPath();
      let pen = false;
      for (let i = 0; i < D.frames; i++) {
        const x = D.truth.x[i];
        if (x === null) { pen = false; continue; }
        const X = px(x / 100), Y = py(D.truth.y[i] / 100);
        if (pen) ctx.lineTo(X, Y); else ctx.moveTo(X, Y);
        pen = true;
      }
      ctx.stroke();
    }
    ctx.fillStyle = "#333333"; ctx.font = "12px sans-serif"; // anchor labels and a 5 m scale bar
    for (const a of D.anchors) ctx.fillText(a.id, px(a.x / 100) + 11, py(a.y / 100) - 9);
    ctx.strokeStyle = "#333333"; ctx.lineWidth = 2; ctx.beginPath();
    ctx.moveTo(px(xmin) + 8, mapH - 10); ctx.lineTo(px(xmin) + 8 + 5 * T.scale, mapH - 10); ctx.stroke();
    ctx.fillText("5 m", px(xmin) + 12 + 5 * T.scale, mapH - 6);
  }
  const plotBox = { l: 58, r: MAP_W - 12, t: 12, b: PLOT_H - 26 };
  let errMax = 0.5;
  const tx = (t) => plotBox.l + (t - D.t0) / Math.max(t1 - D.t0, 1e-9) * (plotBox.r - plotBox.l);
  const ey = (e) => plotBox.b - Math.min(e / errMax, 1) * (plotBox.b - plotBox.t);
  function drawPlotLayer() {
    const ctx = sized(plotLayer, MAP_W, PLOT_H);
    ctx.fillStyle = "#ffffff"; ctx.fillRect(0, 0, MAP_W, PLOT_H);
    const all = [];
    for (const c of D.configs) if (show[c.name]) for (let i = 0; i < D.frames; i++) { const e = errorAt(c, i); if (e !== null) all.push(e); }
    all.sort((a, b) => a - b);
    errMax = all.length ? Math.max(0.1, all[Math.floor(0.995 * (all.length - 1))] * 1.1) : 0.5;
    ctx.strokeStyle = "#999999"; ctx.lineWidth = 1; ctx.strokeRect(plotBox.l, plotBox.t, plotBox.r - plotBox.l, plotBox.b - plotBox.t);
    ctx.fillStyle = "#333333"; ctx.font = "11px sans-serif";
    for (let k = 0; k <= 4; k++) {
      const e = errMax * k / 4, Y = ey(e);
      ctx.fillText(e.toFixed(2), 24, Y + 4);
      ctx.strokeStyle = "#eeeeee"; ctx.beginPath(); ctx.moveTo(plotBox.l, Y); ctx.lineTo(plotBox.r, Y); ctx.stroke();
    }
    const step = t1 - D.t0 > 60 ? 10 : 5;
    for (let t = Math.ceil(D.t0 / step) * step; t <= t1; t += step) ctx.fillText(t + " s", tx(t) - 8, PLOT_H - 8);
    ctx.save(); ctx.translate(12, plotBox.b + 4); ctx.rotate(-Math.PI / 2);
    ctx.fillText(hasTruth ? "position error [m]" : "position sigma [m]", 0, 0); ctx.restore();
    for (const c of D.configs) {
      if (!show[c.name]) continue;
      ctx.strokeStyle = c.colour; ctx.lineWidth = 1.3; ctx.beginPath();
      let pen = false;
      for (let i = 0; i < D.frames; i++) {
        const e = errorAt(c, i);
        if (e === null) { pen = false; continue; }
        const X = tx(D.t0 + i / D.hz), Y = ey(e);
        if (pen) ctx.lineTo(X, Y); else ctx.moveTo(X, Y);
        pen = true;
      }
      ctx.stroke();
    }
  }

  // ---- one frame ------------------------------------------------------------------------------
  function ellipse(ctx, c, i, x, y) {
    if (!c.sx || c.sx[i] === null) return;
    const sx = c.sx[i] / 1000, sy = c.sy[i] / 1000, r = c.rho[i] / 1000;
    const a = sx * sx, b = r * sx * sy, d = sy * sy; // P = [[a, b], [b, d]]
    const m = (a + d) / 2, q = Math.sqrt(((a - d) / 2) ** 2 + b * b);
    const l1 = m + q, l2 = Math.max(m - q, 0), ang = 0.5 * Math.atan2(2 * b, a - d);
    const k = Math.sqrt(CHI2_95) * T.scale;
    ctx.beginPath();
    ctx.ellipse(px(x), py(y), Math.max(k * Math.sqrt(l1), 0.5), Math.max(k * Math.sqrt(l2), 0.5), -ang, 0, 2 * Math.PI);
    ctx.fill(); ctx.stroke();
  }
  function disc(ctx, x, y, r, fill) {
    ctx.beginPath(); ctx.arc(px(x), py(y), r + 1.5, 0, 2 * Math.PI); ctx.fillStyle = "#ffffff"; ctx.fill();
    ctx.beginPath(); ctx.arc(px(x), py(y), r, 0, 2 * Math.PI); ctx.fillStyle = fill; ctx.fill();
  }
  function tagPosition(t) {
    if (hasTruth && show.truth) { const p = truthAt(t); if (p) return p; }
    for (const c of D.configs) if (show[c.name]) { const e = estimateAt(c, t); if (e) return e; }
    return null;
  }
  function drawRanges(ctx, tag, k) {
    if (!show.ranges || k < 0 || tag === null) return;
    D.anchors.forEach((a, j) => {
      const r = D.cycles.range_cm[j][k];
      if (r === null) return;
      const ax = a.x / 100, ay = a.y / 100, dx = ax - tag[0], dy = ay - tag[1], n = Math.hypot(dx, dy) || 1;
      ctx.strokeStyle = linkColour(linkOf(j, k)); ctx.globalAlpha = 0.75; ctx.lineWidth = 1.5;
      ctx.beginPath(); ctx.moveTo(px(tag[0]), py(tag[1])); ctx.lineTo(px(ax), py(ay)); ctx.stroke();
      const ex = tag[0] + dx / n * r / 100, ey2 = tag[1] + dy / n * r / 100, ux = -dy / n * 6, uy = dx / n * 6;
      ctx.globalAlpha = 1; ctx.lineWidth = 2; ctx.beginPath(); // tick at the measured (floor) range
      ctx.moveTo(px(ex) - ux, py(ey2) + uy); ctx.lineTo(px(ex) + ux, py(ey2) - uy); ctx.stroke();
    });
    ctx.globalAlpha = 1;
  }
  function drawEstimates(ctx, t) {
    const i0 = Math.max(0, heldIndex(t) - TRAIL_S * D.hz);
    for (const c of D.configs) {
      if (!show[c.name]) continue;
      const e = estimateAt(c, t);
      ctx.strokeStyle = c.colour; ctx.lineWidth = 1.5; ctx.beginPath();
      let pen = false;
      for (let i = i0; show.trails && i <= heldIndex(t); i++) {
        if (c.x[i] === null) { pen = false; continue; }
        if (pen) ctx.lineTo(px(c.x[i] / 100), py(c.y[i] / 100)); else ctx.moveTo(px(c.x[i] / 100), py(c.y[i] / 100));
        pen = true;
      }
      ctx.stroke();
      if (e === null) continue;
      ctx.fillStyle = c.colour + "26"; ctx.strokeStyle = c.colour; ctx.lineWidth = 1;
      ellipse(ctx, c, e[2], e[0], e[1]);
      disc(ctx, e[0], e[1], 5, c.colour);
    }
  }
  function drawAnchors(ctx, k) {
    D.anchors.forEach((a, j) => {
      const X = px(a.x / 100), Y = py(a.y / 100);
      ctx.fillStyle = "#222222"; ctx.fillRect(X - 9, Y - 9, 18, 18);
      ctx.fillStyle = linkColour(linkOf(j, k)); ctx.fillRect(X - 7, Y - 7, 14, 14);
    });
  }
  function render() {
    const t = state.t, k = cycleAt(t);
    mctx.drawImage(mapLayer, 0, 0, MAP_W, mapH);
    drawRanges(mctx, tagPosition(t), k);
    drawEstimates(mctx, t);
    if (hasTruth && show.truth) { const p = truthAt(t); if (p) disc(mctx, p[0], p[1], 6, D.truth_colour); }
    drawAnchors(mctx, k);
    pctx.drawImage(plotLayer, 0, 0, MAP_W, PLOT_H);
    pctx.strokeStyle = "#d62728"; pctx.lineWidth = 1;
    const cx = Math.round(tx(t)) + 0.5; // on a pixel centre: a crisp 1 px cursor
    pctx.beginPath(); pctx.moveTo(cx, plotBox.t); pctx.lineTo(cx, plotBox.b); pctx.stroke();
    state.rendered += 1;
  }

  // ---- panel ----------------------------------------------------------------------------------
  const slider = document.getElementById("slider"), clock = document.getElementById("clock");
  const playBtn = document.getElementById("play"), errCells = {};
  slider.min = D.t0; slider.max = t1; slider.step = 1 / D.hz; slider.value = D.t0;
  document.getElementById("title").textContent = D.title;
  document.getElementById("subtitle").textContent = D.subtitle;
  function toggle(name, label, colour) {
    const li = document.createElement("li"), box = document.createElement("input");
    box.type = "checkbox"; box.checked = show[name]; box.id = "show-" + name;
    box.addEventListener("change", () => setVisible(name, box.checked));
    const lab = document.createElement("label"); lab.htmlFor = box.id;
    if (colour) { const s = document.createElement("span"); s.className = "swatch"; s.style.background = colour; lab.appendChild(s); }
    lab.appendChild(document.createTextNode(label));
    li.appendChild(box); li.appendChild(lab);
    const err = document.createElement("span"); err.className = "err"; li.appendChild(err); errCells[name] = err;
    document.getElementById("toggles").appendChild(li);
  }
  if (hasTruth) toggle("truth", "truth", D.truth_colour);
  for (const c of D.configs) toggle(c.name, c.name + (c.mae_m !== null ? " (MAE " + c.mae_m.toFixed(3) + " m)" : ""), c.colour);
  if (D.cycles !== null) toggle("ranges", "ranges (tick: measured floor range)", null);
  toggle("trails", "trails (last " + TRAIL_S + " s)", null);
  const tbody = document.querySelector("#anchors tbody"), rows = D.anchors.map((a) => {
    const tr = document.createElement("tr");
    tr.innerHTML = "<td></td><td></td><td></td>"; tr.cells[0].textContent = a.id; tbody.appendChild(tr);
    return tr;
  });
  document.getElementById("legend").textContent = D.link_names.map((n, i) => n + ": " + D.link_colours[i]).join(", ") +
    "; grey: unknown. Ellipses: 95 % position covariance.";
  for (const n of D.notes) { const li = document.createElement("li"); li.textContent = n; document.getElementById("notes").appendChild(li); }
  function updatePanel() {
    const t = state.t, k = cycleAt(t), i = heldIndex(t);
    clock.textContent = "t = " + t.toFixed(2) + " s";
    slider.value = t;
    for (const c of D.configs) { const e = errorAt(c, i); errCells[c.name].textContent = e === null ? "" : "  " + e.toFixed(2) + " m"; }
    D.anchors.forEach((a, j) => {
      const c = linkOf(j, k), r = k >= 0 ? D.cycles.range_cm[j][k] : null;
      rows[j].cells[1].textContent = c >= 0 ? D.link_names[c] : "unknown";
      rows[j].cells[1].style.color = linkColour(c);
      rows[j].cells[2].textContent = r === null ? "" : (r / 100).toFixed(2);
    });
  }

  // ---- control --------------------------------------------------------------------------------
  function setTime(t) { state.t = Math.min(Math.max(Number(t), D.t0), t1); render(); updatePanel(); }
  function setVisible(name, on) {
    show[name] = !!on;
    const box = document.getElementById("show-" + name); if (box) box.checked = !!on;
    drawPlotLayer(); render(); updatePanel();
  }
  function setPlaying(on) {
    state.playing = on && state.t < t1; state.wall = null;
    playBtn.innerHTML = state.playing ? "&#10074;&#10074;" : "&#9654;";
    if (state.playing) requestAnimationFrame(tick);
  }
  function tick(now) {
    if (!state.playing) return;
    if (state.wall !== null) state.t = Math.min(state.t + (now - state.wall) / 1000 * state.speed, t1);
    state.wall = now; render(); updatePanel();
    if (state.t >= t1) setPlaying(false); else requestAnimationFrame(tick);
  }
  slider.addEventListener("input", () => setTime(slider.value));
  playBtn.addEventListener("click", () => { if (state.t >= t1) state.t = D.t0; setPlaying(!state.playing); });
  document.getElementById("speed").addEventListener("change", (ev) => { state.speed = Number(ev.target.value); });
  document.addEventListener("keydown", (ev) => {
    if (ev.target.tagName === "SELECT") return;
    if (ev.code === "Space") { ev.preventDefault(); playBtn.click(); }
    else if (ev.code === "ArrowRight") setTime(state.t + 1);
    else if (ev.code === "ArrowLeft") setTime(state.t - 1);
  });
  function benchmark(n) { // ms per frame of n frames across the run (drawn synchronously)
    const start = performance.now();
    for (let f = 0; f < n; f++) { state.t = D.t0 + (t1 - D.t0) * f / Math.max(n - 1, 1); render(); updatePanel(); }
    const ms = (performance.now() - start) / n;
    setTime(D.t0);
    return ms;
  }

  drawMapLayer(); drawPlotLayer(); setTime(D.t0);
  // for scripted checks (the tests): the world -> CSS-pixel transform of the map canvas and control
  window.forktrackReplay = {
    transform: T, plotBox: plotBox, t0: D.t0, t1: t1, setTime: setTime, setVisible: setVisible, setPlaying: setPlaying,
    time: () => state.t, rendered: () => state.rendered, worldToPixel: (x, y) => [px(x), py(y)], benchmark: benchmark,
    linkClasses: (t) => D.anchors.map((a, j) => linkOf(j, cycleAt(t))), ready: true,
  };
})();
