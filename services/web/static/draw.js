// The canvas: the gain map in metres (cells in the heatmap's 11 colours, obstacles white) or, with the
// uncertainty layer, its posterior std (blue: pinned down by measurements, red: the prior alone, as
// common/twin/figure.py draws it), a metric grid, the colour bar, the access points, every job's path, the
// selected SCoTT job's coarse path and focus areas, the robots' measurements (dots in the gain's colour),
// the paths they follow (the current one bold, earlier replans fainter), their executed trajectories, and
// the form's start and goal.  Drawing only; what it drew it names in T.legend (the page's legend).
"use strict";

const Draw = (() => {
  const M = { left: 56, right: 118, top: 16, bottom: 44 };  // margins: axes on the left and bottom, colour bar right
  let cells = null, cellsVersion = null;                   // the map as an nx x ny image, made once per version

  function frame(canvas, map) {
    const w = canvas.clientWidth, h = canvas.clientHeight;
    const [x0, x1, y0, y1] = map.extent;
    const s = Math.min((w - M.left - M.right) / (x1 - x0), (h - M.top - M.bottom) / (y1 - y0));
    const f = { s, x0, x1, y0, y1, w, h, left: M.left, top: M.top, pw: (x1 - x0) * s, ph: (y1 - y0) * s };
    f.px = (x, y) => [f.left + (x - x0) * s, f.top + (y1 - y) * s];
    f.world = (u, v) => [x0 + (u - f.left) / s, y1 - (v - f.top) / s];
    return f;
  }

  // a cell's palette level: the map's gain, or with `unc` how well it is known, 10 (std 0) .. 0 (std sigma)
  function level(map, unc, n) {
    if (!unc) return map.levels[n];
    const s = unc.std[n];
    return s === null || map.levels[n] < 0 ? -1 : Math.round(10 * (1 - Math.min(1, s / (unc.sigma || 1))));
  }

  function cellImage(map, unc) {
    const version = unc && unc.std.length === map.nx * map.ny ? `${map.version} std ${unc.version}` : map.version;
    if (cellsVersion === version) return cells;
    if (version === map.version) unc = null;
    const c = document.createElement("canvas");
    c.width = map.nx; c.height = map.ny;
    const g = c.getContext("2d"), img = g.createImageData(map.nx, map.ny);
    for (let j = 0; j < map.ny; j++) {
      for (let i = 0; i < map.nx; i++) {
        const lv = level(map, unc, j * map.nx + i), k = 4 * ((map.ny - 1 - j) * map.nx + i);  // row 0 is the top
        const rgb = lv < 0 ? [255, 255, 255] : map.palette[lv];
        img.data[k] = rgb[0]; img.data[k + 1] = rgb[1]; img.data[k + 2] = rgb[2]; img.data[k + 3] = 255;
      }
    }
    g.putImageData(img, 0, 0);
    cells = c; cellsVersion = version;
    return c;
  }

  const rgb = (c, a = 1) => `rgba(${c[0]},${c[1]},${c[2]},${a})`;

  function grid(g, f) {
    const span = Math.max(f.x1 - f.x0, f.y1 - f.y0), step = span > 20 ? 5 : span > 8 ? 2 : 1;
    g.strokeStyle = "rgba(40,40,40,0.28)"; g.lineWidth = 1; g.fillStyle = "#222"; g.font = "12px sans-serif";
    g.textAlign = "center"; g.textBaseline = "top";
    for (let x = Math.ceil(f.x0 / step) * step; x <= f.x1; x += step) {
      const [u] = f.px(x, 0);
      g.beginPath(); g.moveTo(u, f.top); g.lineTo(u, f.top + f.ph); g.stroke();
      g.fillText(String(x), u, f.top + f.ph + 4);
    }
    g.textAlign = "right"; g.textBaseline = "middle";
    for (let y = Math.ceil(f.y0 / step) * step; y <= f.y1; y += step) {
      const [, v] = f.px(0, y);
      g.beginPath(); g.moveTo(f.left, v); g.lineTo(f.left + f.pw, v); g.stroke();
      g.fillText(String(y), f.left - 6, v);
    }
    g.textAlign = "center"; g.textBaseline = "alphabetic";
    g.fillText("x [m]", f.left + f.pw / 2, f.top + f.ph + 36);
    g.save(); g.translate(16, f.top + f.ph / 2); g.rotate(-Math.PI / 2); g.fillText("y [m]", 0, 0); g.restore();
    g.strokeStyle = "#333"; g.strokeRect(f.left, f.top, f.pw, f.ph);
  }

  function colourBar(g, f, map, unc) {
    const n = map.palette.length, x = f.left + f.pw + 26, bw = 18, bh = Math.min(f.ph, 360) / n;
    const norm = map.normalization || {}, top = f.top + 18;
    g.font = "11px sans-serif"; g.fillStyle = "#222"; g.textAlign = "left"; g.textBaseline = "middle";
    g.fillText(unc ? "std (dB)" : norm.db_min != null ? "g   path gain" : "gain g", x - 14, f.top + 4);
    for (let k = 0; k < n; k++) {
      const y = top + (n - 1 - k) * bh;
      g.fillStyle = rgb(map.palette[k]); g.fillRect(x, y, bw, bh);
      g.fillStyle = "#222"; g.textAlign = "right";
      g.fillText(unc ? ((unc.sigma || 1) * (1 - k / 10)).toFixed(1) : (k / 10).toFixed(1), x - 3, y + bh / 2);
      if (norm.db_min != null && !unc) {
        const db = norm.db_min + (k / (n - 1)) * (norm.db_max - norm.db_min);
        g.textAlign = "left"; g.fillText(`${db.toFixed(1)} dB`, x + bw + 4, y + bh / 2);
      }
    }
    g.strokeStyle = "#333"; g.strokeRect(x, top, bw, n * bh);
    g.fillStyle = "#fff"; g.fillRect(x, top + n * bh + 8, bw, 12); g.strokeRect(x, top + n * bh + 8, bw, 12);
    g.fillStyle = "#222"; g.textAlign = "left"; g.fillText("obstacle", x + bw + 4, top + n * bh + 14);
  }

  function line(g, f, pts, colour, width, dash) {
    if (!pts || pts.length < 2) return;
    g.setLineDash(dash || []); g.lineJoin = "round"; g.lineCap = "round";
    g.beginPath();
    pts.forEach((p, k) => { const [u, v] = f.px(p[0], p[1]); k ? g.lineTo(u, v) : g.moveTo(u, v); });
    g.strokeStyle = colour; g.lineWidth = width; g.stroke(); g.setLineDash([]);
  }

  function pin(g, f, p, label, colour) {
    const [u, v] = f.px(p[0], p[1]);
    g.beginPath(); g.arc(u, v, 7, 0, 2 * Math.PI); g.fillStyle = colour; g.fill();
    g.strokeStyle = "#fff"; g.lineWidth = 2; g.stroke();
    g.fillStyle = "#fff"; g.font = "bold 10px sans-serif"; g.textAlign = "center"; g.textBaseline = "middle";
    g.fillText(label, u, v + 0.5);
  }

  function accessPoints(g, f, map) {
    for (const ap of map.access_points || []) {
      const [u, v] = f.px(ap.x, ap.y);
      g.beginPath(); g.moveTo(u, v - 9); g.lineTo(u - 8, v + 6); g.lineTo(u + 8, v + 6); g.closePath();
      g.fillStyle = "#111"; g.fill(); g.strokeStyle = "#fff"; g.lineWidth = 1.5; g.stroke();
      g.fillStyle = "#111"; g.font = "bold 12px sans-serif"; g.textAlign = "left"; g.textBaseline = "middle";
      g.fillText(`${ap.name || "AP"}${ap.frequency_ghz ? ` ${ap.frequency_ghz} GHz` : ""}`, u + 11, v);
    }
  }

  function focusAreas(g, f, areas, colour) {
    for (const a of areas || []) {
      const [u, v] = f.px(a.center[0], a.center[1]);
      g.beginPath(); g.arc(u, v, a.radius * f.s, 0, 2 * Math.PI);
      g.setLineDash([6, 4]); g.strokeStyle = "#000"; g.lineWidth = 2.5; g.stroke();
      g.setLineDash([6, 4]); g.strokeStyle = colour; g.lineWidth = 1.2; g.stroke(); g.setLineDash([]);
      g.fillStyle = "#000"; g.font = "bold 13px sans-serif"; g.textAlign = "center"; g.textBaseline = "middle";
      g.fillText(String(a.index + 1), u, v);
    }
  }

  function trail(g, f, pts, palette) {
    if (pts.length < 2) return;
    line(g, f, pts, "rgba(0,0,0,0.85)", 5);
    g.lineWidth = 2.5; g.lineCap = "round";
    for (let k = 1; k < pts.length; k++) {
      const a = f.px(pts[k - 1][0], pts[k - 1][1]), b = f.px(pts[k][0], pts[k][1]), gain = pts[k][2];
      g.strokeStyle = gain == null ? "#fff" : rgb(palette[Math.max(0, Math.min(10, Math.round(gain * 10)))]);
      g.beginPath(); g.moveTo(a[0], a[1]); g.lineTo(b[0], b[1]); g.stroke();
    }
  }

  // measurements as dots in the colour of their gain on the map's scale (the prior's normalization)
  function measured(g, f, pts, map) {
    const norm = map.normalization || {}, span = (norm.db_max - norm.db_min) || 1, rad = Math.max(2, 0.04 * f.s);
    if (norm.db_min == null) return;
    g.lineWidth = 1; g.strokeStyle = "rgba(0,0,0,0.8)";
    for (const [x, y, db] of pts) {
      const [u, v] = f.px(x, y), lv = Math.max(0, Math.min(10, Math.round(10 * (db - norm.db_min) / span)));
      g.beginPath(); g.arc(u, v, rad, 0, 2 * Math.PI); g.fillStyle = rgb(map.palette[lv]); g.fill(); g.stroke();
    }
  }

  // the paths a robot followed in its current drive: the latest bold, earlier ones fainter the older they are
  function followed(g, f, paths) {
    paths.forEach((p, k) => {
      const age = paths.length - 1 - k;
      if (age) { line(g, f, p.path, `rgba(0,0,0,${Math.max(0.15, 0.55 - 0.1 * age)})`, 2, [5, 4]); return; }
      line(g, f, p.path, "rgba(0,0,0,0.9)", 6);
      line(g, f, p.path, "#ffffff", 3);
    });
  }

  function robot(g, f, id, r) {
    if (!r.pose) return;
    const [u, v] = f.px(r.pose.x, r.pose.y), rad = Math.max(6, 0.12 * f.s), yaw = r.pose.yaw || 0;
    g.beginPath(); g.arc(u, v, rad, 0, 2 * Math.PI); g.fillStyle = "#1b1b1b"; g.fill();
    g.strokeStyle = "#fff"; g.lineWidth = 2; g.stroke();
    g.beginPath(); g.moveTo(u, v); g.lineTo(u + rad * 1.6 * Math.cos(yaw), v - rad * 1.6 * Math.sin(yaw));
    g.strokeStyle = "#ffeb3b"; g.lineWidth = 3; g.stroke();
    g.fillStyle = "#111"; g.font = "bold 12px sans-serif"; g.textAlign = "left"; g.textBaseline = "bottom";
    g.fillText(id, u + rad + 2, v - rad);
  }

  // everything, in layers: map, grid, colour bar, paths, the selected job's SCoTT parts, robots, pins
  function all(canvas, T) {
    const map = T.state.map, dpr = window.devicePixelRatio || 1;
    if (canvas.width !== Math.round(canvas.clientWidth * dpr) || canvas.height !== Math.round(canvas.clientHeight * dpr)) {
      canvas.width = Math.round(canvas.clientWidth * dpr); canvas.height = Math.round(canvas.clientHeight * dpr);
    }
    const g = canvas.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = "#fff"; g.fillRect(0, 0, canvas.clientWidth, canvas.clientHeight);
    if (!map) { g.fillStyle = "#555"; g.font = "16px sans-serif"; g.fillText("waiting for the gain map…", 40, 40); return null; }
    const f = frame(canvas, map), legend = T.legend = [];
    const key = (layer, label, colour, width, dash, extra) => legend.push({ layer, label, colour, width, dash, ...extra });
    g.imageSmoothingEnabled = false;
    const unc = T.layers.uncertainty && T.uncertainty && T.uncertainty.std.length === map.nx * map.ny ? T.uncertainty : null;
    g.drawImage(cellImage(map, unc), f.left, f.top, f.pw, f.ph);
    grid(g, f); colourBar(g, f, map, unc);
    g.save(); g.beginPath(); g.rect(f.left, f.top, f.pw, f.ph); g.clip();  // overlays stay on the map
    accessPoints(g, f, map);
    if ((map.access_points || []).length) key("ap", "access point", "#111", 0, false, { kind: "tri" });
    const colours = T.hello ? T.hello.path_rgb : [[255, 0, 255]];
    const ids = [...T.jobs.keys()];
    ids.forEach((id, k) => {  // the latest 8 jobs' paths (after an evaluation, hundreds), and the selected one
      const v = T.view(id), sel = id === T.selected, c = colours[k % colours.length];
      if (!v.path || (k < ids.length - 8 && !sel)) return;
      const casing = c[0] + c[1] + c[2] > 384 ? "rgba(0,0,0,0.8)" : "rgba(255,255,255,0.9)";
      if (sel) line(g, f, v.path, casing, 7);
      line(g, f, v.path, rgb(c, sel ? 1 : 0.75), sel ? 4 : 2.5);
      key("job", `${v.method || "job"} ${id}${sel ? " (selected)" : ""}`, rgb(c, sel ? 1 : 0.75), sel ? 4 : 2.5, false,
        sel ? { casing } : {});
    });
    if (T.selected && T.jobs.has(T.selected)) {
      const v = T.view(T.selected), c = colours[ids.indexOf(T.selected) % colours.length];
      if (v.coarse) {
        line(g, f, v.coarse.path, "rgba(0,0,0,0.9)", 2, [8, 6]);
        key("coarse", "SCoTT's coarse path (waypoints: squares)", "rgba(0,0,0,0.9)", 2, true);
        for (const w of v.coarse.waypoints || []) {
          const [u, vv] = f.px(w[0], w[1]);
          g.fillStyle = "#000"; g.fillRect(u - 4, vv - 4, 8, 8); g.fillStyle = "#fff"; g.fillRect(u - 2, vv - 2, 4, 4);
        }
      }
      focusAreas(g, f, v.areas, rgb(c));
      if ((v.areas || []).length) key("focus", "SCoTT's focus areas (numbered)", rgb(c), 2, true, { kind: "disc" });
      if (v.start) pin(g, f, v.start, "S", "#2e7d32");
      if (v.goal) pin(g, f, v.goal, "G", "#c62828");
    }
    const robots = Object.values(T.state.robots || {});
    for (const r of robots) followed(g, f, r.paths || []);
    if (robots.some((r) => (r.paths || []).length)) key("followed", "the path a robot follows", "#ffffff", 3, false, { casing: "#000" });
    if (robots.some((r) => (r.paths || []).length > 1)) key("replaced", "earlier paths it followed (replaced by a replan)", "rgba(0,0,0,0.4)", 2, true);
    for (const [id, r] of Object.entries(T.state.robots || {})) trail(g, f, r.trail || [], map.palette);
    if (robots.some((r) => (r.trail || []).length > 1)) key("trail", "executed trajectory (in the gain it met)", "rgba(0,0,0,0.85)", 5, false);
    for (const r of robots) if (T.layers.measurements) measured(g, f, r.measured || [], map);
    if (T.layers.measurements && robots.some((r) => (r.measured || []).length)) key("measured", "measurements (their gain's colour)", "#000", 0, false, { kind: "dot" });
    for (const [id, r] of Object.entries(T.state.robots || {})) robot(g, f, id, r);
    g.restore();
    for (const [name, label, colour] of [["start", "S", "#43a047"], ["goal", "G", "#e53935"]]) {
      const p = T.formPoint(name);
      if (p) pin(g, f, p, label, colour);
      if (p || (T.selected && T.view(T.selected)[name])) key(name, `${name} (${label})`, colour, 0, false, { kind: "pin" });
    }
    return f;
  }

  return { all, frame };
})();
