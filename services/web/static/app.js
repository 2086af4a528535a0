// The page: state from the web service's event stream (hello, snapshot, then live events), panels, and
// forms whose every action is one POST that the service maps to the CLI's Zenoh call.  No logic of its
// own beyond drawing: what it shows is what the messages say.
"use strict";

const $ = (s, el = document) => el.querySelector(s);
const h = (tag, attrs = {}, ...kids) => {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "text") el.textContent = v; else if (k.startsWith("on")) el.addEventListener(k.slice(2), v);
    else if (v !== null && v !== undefined && v !== false) el.setAttribute(k, v === true ? "" : v);
  }
  el.append(...kids.filter((k) => k !== null && k !== undefined));
  return el;
};
const num = (v, d = 3) => (v === null || v === undefined ? "–" : Number(v).toFixed(d));
const FINAL = ["done", "failed", "cancelled"];

const T = {
  hello: null, state: { map: null, robots: {}, vlm: {} }, jobs: new Map(), drives: new Map(),
  services: new Map(), methods: {}, selected: null, frame: null,
  layers: { measurements: true, uncertainty: false }, uncertainty: null,  // the std the uncertainty layer draws
  stats: { count: {}, since: performance.now() }, dirty: new Set(),
  // what the canvas draws of a job, read from its parts: the path, SCoTT's coarse path and focus areas
  view(id) {
    const p = T.jobs.get(id) || {}, res = p.result || {}, r = res.result || {}, s = r.scott || {};
    const coarse = s.coarse || p.coarse;
    const pts = (ws) => (ws || []).filter((w) => w && (Array.isArray(w) || w.x !== null)).map((w) => (Array.isArray(w) ? w : [w.x, w.y]));
    return {
      path: r.path || (p.path && p.path.path) || null,
      coarse: coarse ? { path: coarse.path, waypoints: pts(coarse.waypoints) } : null,
      areas: (s.focus && s.focus.areas) || (p.focus && p.focus.areas) || null,
      start: res.request && res.request.start, goal: res.request && res.request.goal,
      method: r.method || (res.request && res.request.method) || T.methods[id] || (p.progress && p.progress.method) || "",
    };
  },
  formPoint(name) {
    const el = $(`#plan-form [name=${name}]`);
    if (!el) return null;
    const v = el.value.split(",").map(Number);
    return v.length === 2 && v.every(Number.isFinite) ? v : null;
  },
};
window.twin = T;

// -- the event stream ------------------------------------------------------------------------------
function count(name) { T.stats.count[name] = (T.stats.count[name] || 0) + 1; }
function on(name, fn) {
  T.source.addEventListener(name, (e) => { count(name); fn(JSON.parse(e.data)); });
}
function connect() {
  T.source = new EventSource("events");
  T.source.onopen = () => setConn("live", "live");
  T.source.onerror = () => setConn("down", "reconnecting…");
  on("hello", onHello);
  on("snapshot", onSnapshot);
  on("map", (m) => {
    T.state.map = m;
    if (!m.calibrated_from) for (const r of Object.values(T.state.robots)) r.measured = [];  // reset: dropped
    if (T.layers.uncertainty) fetchUncertainty();
    mark("map", "robots");
  });
  on("job", (d) => {
    if (!T.jobs.has(d.job)) T.jobs.set(d.job, {});
    T.jobs.get(d.job)[d.part] = d.msg; mark("jobs");
  });
  on("drive", (d) => {
    if (!T.drives.has(d.job)) T.drives.set(d.job, {});
    const x = T.drives.get(d.job);
    if (d.robot) x.robot = d.robot;
    if (d.plan_job) x.plan_job = d.plan_job;
    if (d.part) x[d.part] = d.msg;
    mark("jobs", "robots");
  });
  on("pose", (d) => {
    const r = robotOf(d.robot);
    if (d.new) { r.trail = []; r.drive = null; }
    r.pose = d.pose; r.trail.push([d.pose.x, d.pose.y, d.pose.gain]);
    mark("robots");
  });
  on("robot", (d) => { T.state.robots[d.robot] = d; mark("robots"); });
  on("gain", (d) => {  // a measurements batch: [x, y, dB] samples, the newest max_measured kept
    const r = robotOf(d.robot);
    r.measured.push(...d.samples); r.measured.splice(0, r.measured.length - T.hello.max_measured);
    mark("robots");
  });
  on("path", (d) => {  // the path a robot follows: a drive's first, then each replan
    const r = robotOf(d.robot);
    if (d.new) r.paths = [];
    r.paths.push(d.path); r.paths.splice(0, r.paths.length - 8);
    mark("robots");
  });
  on("health", (d) => { T.services.set(d.instance, d); mark("services"); });
  on("vlm", (d) => { T.state.vlm = d; mark("vlm"); });
}
function onHello(d) { T.hello = d; setupLayers(); setupForms(); }
function onSnapshot(s) {
  T.state = { map: s.map, robots: s.robots || {}, vlm: s.vlm || {} };
  T.jobs = new Map(s.jobs); T.drives = new Map(s.drives);
  T.services = new Map(s.services.map((x) => [x.instance, x]));
  if (!T.jobs.has(T.selected)) T.selected = s.jobs.length ? s.jobs[s.jobs.length - 1][0] : null;  // the latest
  mark("map", "jobs", "robots", "services", "vlm");
}
// `?static`: one snapshot of the state and no event stream, so a headless browser's screenshot is taken
// once the page has drawn (document.body.dataset.ready = "static") instead of waiting on an open stream
async function loadStatic() {
  setConn("static", "static snapshot");
  try {
    const [hello, state] = await Promise.all(["api/hello", "api/state"].map((u) => fetch(u).then((r) => r.json())));
    onHello(hello); onSnapshot(state);
    requestAnimationFrame(() => { document.body.dataset.ready = "static"; });
  } catch (e) { showError(`static snapshot: ${e}`, "network"); }
}
function robotOf(id) {
  return T.state.robots[id] || (T.state.robots[id] = { pose: null, trail: [], drive: null, measured: [], paths: [] });
}
function setConn(state, text) { const c = $("#conn"); c.dataset.state = state; c.textContent = text; }

// redraw once per frame, whatever the event rate
let pending = false;
function mark(...what) {
  what.forEach((w) => T.dirty.add(w));
  if (!pending) { pending = true; requestAnimationFrame(render); }
}
function render() {
  pending = false;
  const d = T.dirty; T.dirty = new Set();
  T.frame = Draw.all($("#map"), T);
  renderLegend();  // the legend's rows take from the canvas's height: draw again at the new size
  if (T.frame && T.frame.h !== $("#map").clientHeight) T.frame = Draw.all($("#map"), T);
  if (d.has("map")) renderMapInfo();
  if (d.has("jobs")) { renderJobs(); renderExplanations(); renderDriveJobs(); }
  if (d.has("robots") || d.has("jobs")) { renderRobots(); renderReplans(); }
  if (d.has("services")) renderServices();
  if (d.has("vlm")) renderVlm();
}

// -- panels ----------------------------------------------------------------------------------------
// what the canvas drew, each layer named with its line style (Draw.all lists them in T.legend)
function renderLegend() {
  $("#legend").replaceChildren(...(T.legend || []).map((e) => {
    const swatch = h("span", { class: `swatch ${e.kind || "line"}` });
    if (e.kind === "line" || !e.kind) swatch.style.borderTop = `${e.width}px ${e.dash ? "dashed" : "solid"} ${e.colour}`;
    else if (e.kind === "tri") swatch.style.borderBottomColor = e.colour;
    else swatch.style.borderColor = e.colour;
    if (e.casing) swatch.style.outline = `1px solid ${e.casing}`;
    return h("li", { "data-layer": e.layer }, swatch, e.label);
  }));
}

function renderMapInfo() {
  const m = T.state.map;
  $("#scene").textContent = T.hello ? `· ${T.hello.scene}` : "";
  $("#map-info").textContent = m ? `map ${m.name} ${m.version} · ${m.nx}×${m.ny} waypoints at ${m.resolution} m` +
    (m.backend ? ` · ${m.backend}` : "") : "no gain map yet";
  const src = $("#map-source");
  src.dataset.calibratedFrom = m && m.calibrated_from ? m.calibrated_from : 0;
  src.textContent = !m ? "" : m.calibrated_from ? `calibrated from ${m.calibrated_from.toLocaleString("en")} measurements`
    : "the prior (no measurements yet)";
  const u = T.uncertainty;
  const known = u ? u.std.filter((v) => v !== null) : [];
  $("#uncertainty-info").textContent = T.layers.uncertainty && u ?
    `std ${num(Math.min(...known), 1)}–${num(u.sigma, 1)} dB · ${u.samples} samples in ${u.cells} cells` : "";
}

// the uncertainty layer: the current map's std, fetched when the layer is on and at each new map version
async function fetchUncertainty() {
  let r, msg;
  try { r = await fetch("api/uncertainty"); msg = await r.json(); } catch (e) { showError(`uncertainty: ${e}`, "network"); return; }
  if (!r.ok) { showError(`uncertainty: ${msg.message}`, msg.error); return; }
  T.uncertainty = msg; mark("map");
}

function setupLayers() {
  for (const name of Object.keys(T.layers)) {
    const box = $(`#layer-${name}`);
    box.checked = T.layers[name];
    box.onchange = () => {
      T.layers[name] = box.checked;
      if (name === "uncertainty" && box.checked) fetchUncertainty();
      mark("map");
    };
  }
}

function renderReplans() {
  const rows = [];
  for (const [id, r] of Object.entries(T.state.robots || {}).sort()) {
    (r.paths || []).forEach((p, k) => rows.push(h("li", { "data-robot": id, "data-replan": p.replan, "data-why": p.why,
      "data-points": p.path.length, class: k === r.paths.length - 1 ? "current" : "" },
      h("b", { text: `${id} #${p.replan}` }), ` t ${num(p.t, 1)} s · ${p.why.replace("_", " ")} · surplus ${num(p.surplus, 2)}` +
        ` · ${p.path.length} points` + (p.map_version ? ` · map ${p.map_version}` : ""))));
  }
  $("#replans").replaceChildren(...(rows.length ? rows : [h("li", { class: "muted", text: "no path followed yet" })]));
}

function renderServices() {
  const ul = $("#services");
  ul.replaceChildren(...[...T.services.values()].sort((a, b) => a.instance.localeCompare(b.instance)).map((s) =>
    h("li", { "data-service": s.service, "data-instance": s.instance, "data-alive": String(s.alive),
      class: s.alive ? "up" : "down" }, h("span", { class: "dot" }), `${s.instance} `,
      h("span", { class: "muted", text: s.alive ? "up" : `down since ${new Date(s.since * 1000).toTimeString().slice(0, 8)}` }))));
}

function renderVlm() {
  const v = T.state.vlm || {}, live = v.live || [];
  $("#vlm").replaceChildren(h("div", { id: "vlm-active", "data-site": v.active || "" },
    "active: ", h("b", { text: v.active || "–" }), live.includes(v.active) ? " (live)" : " (not live)"),
    h("div", { class: "muted", text: `order ${(v.order || []).join(" > ") || "–"} · live ${live.join(", ") || "none"}` }));
  const sel = $("#vlm-form [name=site]"), keep = sel && sel.value;
  if (!sel) return;
  sel.replaceChildren(...[...new Set([...(v.order || []), ...live])].map((s) => h("option", { value: s, text: s })));
  sel.value = keep || v.active || "";
}

function jobSummary(id, p) {
  const res = p.result, r = res && res.result, prog = p.progress || {};
  if (res && res.error) return h("div", { class: "err", text: `${res.error.error}: ${res.error.message}` });
  if (r && r.path) {
    return h("div", { class: r.feasible ? "ok" : "warn",
      text: `${num(r.length)} m · avg gain ${num(r.avg_gain)} (G ${r.threshold}) · ${r.feasible ? "feasible" : "infeasible"}` +
        (r.optimal ? " · optimal" : "") + (r.reason ? ` · ${r.reason}` : "") });
  }
  if (r) return h("div", { class: "warn", text: `no path: ${r.reason || ""}` });
  return h("div", { class: "muted", text: `${prog.stage || ""} ${prog.message || ""}` });
}

function renderJobs() {
  const items = [...T.jobs.entries()].reverse().map(([id, p]) => {
    const v = T.view(id), prog = p.progress || {}, state = (p.result && p.result.state) || prog.state || "queued";
    const li = h("li", { "data-job": id, "data-kind": "plan", "data-state": state, "data-method": v.method,
      "data-path-points": v.path ? v.path.length : 0, "data-focus-areas": v.areas ? v.areas.length : 0,
      class: id === T.selected ? "selected" : "", onclick: () => { T.selected = id; mark("jobs"); } },
      h("div", {}, h("b", { text: v.method || "job" }), ` ${id} `, h("span", { class: `state ${state}`, text: state }),
        FINAL.includes(state) ? null : cancelButton("plan", id),
        v.path && state === "done" ? h("a", { href: `api/heatmap.png?width=900&job=${id}`, target: "_blank",
          text: "PNG", title: "the heatmap service's rendering", onclick: (e) => e.stopPropagation() }) : null),
      h("progress", { max: 1, value: prog.fraction || 0 }), jobSummary(id, p));
    return li;
  });
  const drives = [...T.drives.entries()].reverse().map(([id, d]) => {
    const res = d.result, prog = d.progress || {}, state = (res && res.state) || prog.state || "queued";
    const r = res && res.result;
    return h("li", { "data-job": id, "data-kind": "drive", "data-state": state, "data-robot": d.robot || "" },
      h("div", {}, h("b", { text: "drive" }), ` ${d.robot || "?"} ${id} `, h("span", { class: `state ${state}`, text: state }),
        FINAL.includes(state) ? null : cancelButton("drive", id)),
      h("progress", { max: 1, value: prog.fraction || 0 }),
      res && res.error ? h("div", { class: "err", text: res.error.message }) :
        h("div", { class: r ? (r.reached ? "ok" : "warn") : "muted", text: r ? `${r.reached ? "reached the goal" : r.message || "did not arrive"}` +
          ` · experienced gain ${num(r.experienced_gain)} (planned ${num(r.planned_gain)}) · ${num(r.driven_length, 2)} m in ${num(r.sim_time_s, 1)} s` +
          (r.measurements ? ` · ${r.measurements.count} measurements` : "") + (r.replans ? ` · ${r.replans.length} replan(s)` : "")
          : prog.message || "" }));
  });
  $("#jobs").replaceChildren(...drives, ...items);
}

function cancelButton(kind, id) {
  return h("button", { class: "cancel", "data-cancel": id, onclick: (e) => { e.stopPropagation(); act("cancel", { kind, job: id }); },
    text: "cancel" });
}

function renderRobots() {
  const ul = $("#robots");
  ul.replaceChildren(...Object.entries(T.state.robots || {}).sort().map(([id, r]) => {
    const p = r.pose, d = r.drive;
    return h("li", { "data-robot": id, "data-x": p ? p.x : "", "data-y": p ? p.y : "", "data-t": p ? p.t : "",
      "data-trail": (r.trail || []).length, "data-experienced-gain": d && d.experienced_gain != null ? d.experienced_gain : "" },
      h("b", { text: id }), p ? ` (${num(p.x, 2)}, ${num(p.y, 2)}) m · yaw ${num(p.yaw, 2)} · ${num(p.speed, 2)} m/s · gain ${num(p.gain, 1)} · t ${num(p.t, 1)} s`
        : " no pose yet",
      d ? h("div", { class: d.reached ? "ok" : "warn", text: `experienced gain ${num(d.experienced_gain)} · planned ${num(d.planned_gain)}` +
        ` · G ${d.threshold ?? "–"} · ${d.reached ? "reached the goal" : "did not arrive"}` }) : null);
  }));
}

function renderDriveJobs() {
  const sel = $("#drive-form [name=job]"), keep = sel && sel.value;
  if (!sel) return;
  const done = [...T.jobs.entries()].filter(([id, p]) => p.result && p.result.state === "done" && T.view(id).path).reverse();
  sel.replaceChildren(...done.map(([id]) => h("option", { value: id, text: `${T.view(id).method} ${id}` })));
  if (T.selected && done.some(([id]) => id === T.selected)) sel.value = T.selected; else if (keep) sel.value = keep;
}

function renderExplanations() {
  const id = T.selected, box = $("#explanations");
  $("#explain-job").textContent = id ? `job ${id}` : "";
  const p = id && T.jobs.get(id);
  if (!p) return box.replaceChildren(h("p", { class: "muted", text: "select a SCoTT job" }));
  const r = (p.result && p.result.result) || {}, s = r.scott || {}, coarse = s.coarse || p.coarse, focus = s.focus || p.focus;
  const out = [];
  if (coarse) {
    out.push(h("h3", { text: "1 · coarse path" }), h("p", { class: "strategy", text: coarse.strategy || "" }));
    const why = (coarse.waypoints || []).map((w, k) => (w && w.explanation) || (coarse.explanations || [])[k]).filter(Boolean);
    out.push(h("ol", { id: "coarse-waypoints" }, ...why.map((t) => h("li", { text: t }))));
  }
  if (focus) {
    out.push(h("h3", { text: "2 · focus areas" }), h("p", { class: "strategy", text: focus.strategy || "" }),
      h("ol", { id: "focus-areas" }, ...(focus.areas || []).map((a) => h("li", { "data-area": a.index, value: a.index + 1 },
        h("span", { class: "muted", text: `(${num(a.center[0], 2)}, ${num(a.center[1], 2)}) r ${a.radius} m: ` }), a.explanation || ""))));
  }
  for (const e of s.refine || []) {
    out.push(h("div", { class: "refine", "data-area": e.area },
      h("h3", { text: `3 · area ${e.area + 1}${e.adopted ? "" : " (not adopted)"}` }), h("p", { class: "strategy", text: e.strategy || "" }),
      h("ul", {}, ...(e.waypoints || []).map((w) => h("li", { text: `${w.id} g ${w.gain}: ${w.explanation || ""}` })))));
  }
  if (s.repairs) {
    const rep = s.repairs;
    out.push(h("p", { class: "muted", text: `model's own route: ${s.model_route ? "yes" : "no (repaired)"} · snapped ${rep.snapped.points},` +
      ` moved ${rep.moved.points}, dropped ${rep.dropped.points}, ${num(rep.detour_m || 0, 2)} m detour` }));
  }
  for (const e of s.errors || []) out.push(h("p", { class: "err", text: `${e.subtask}: ${e.message}` }));
  box.replaceChildren(...(out.length ? out : [h("p", { class: "muted", text: "not a SCoTT job (no model reasoning)" })]));
}

// -- actions ---------------------------------------------------------------------------------------
function showError(text, code) {
  const box = $("#errors"), el = h("div", { class: "error", "data-code": code || "", text },
    h("button", { text: "×", onclick: () => el.remove(), "aria-label": "dismiss" }));
  box.prepend(el);
  while (box.children.length > 5) box.lastChild.remove();
}

async function act(name, body) {
  let r, msg;
  try {
    r = await fetch(`api/${name}`, { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
    msg = await r.json();
  } catch (e) { showError(`${name}: ${e}`, "network"); return null; }
  if (!r.ok) { showError(`${name}: ${msg.message}`, msg.error); return null; }
  return msg;
}

function paramFields() {
  const m = (T.hello.methods || []).find((x) => x.name === $("#plan-form [name=method]").value);
  $("#param-fields").replaceChildren(...(m ? m.params : []).map((p) => h("label", { title: p.help }, `${p.name} `,
    p.choices ? h("select", { name: `p-${p.name}`, "data-default": p.default }, ...p.choices.map((c) => h("option", { value: c, text: c, selected: c === p.default })))
      : h("input", { name: `p-${p.name}`, value: String(p.default), "data-default": String(p.default), size: 8 }))));
}

function setupForms() {
  const ro = T.hello.read_only;
  document.body.classList.toggle("read-only", ro);
  if (ro) { $("#actions").remove(); return; }
  const form = $("#plan-form"), methods = $("#plan-form [name=method]");
  methods.replaceChildren(...T.hello.methods.map((m) => h("option", { value: m.name, text: m.title })));
  methods.value = T.hello.default_method;
  methods.onchange = paramFields; paramFields();
  form.onsubmit = async (e) => {
    e.preventDefault();
    const params = {};
    for (const el of $("#param-fields").querySelectorAll("[name]")) if (el.value !== el.dataset.default) params[el.name.slice(2)] = el.value;
    const body = { start: form.start.value, goal: form.goal.value, threshold: Number(form.threshold.value), method: methods.value, params };
    const msg = await act("plan", body);
    if (msg) { T.methods[msg.job] = msg.method; if (!T.jobs.has(msg.job)) T.jobs.set(msg.job, {}); T.selected = msg.job; mark("jobs"); }
  };
  const robots = $("#drive-form [name=robot]");
  robots.replaceChildren(...T.hello.robots.map((r) => h("option", { value: r, text: r })));
  $("#drive-form").onsubmit = (e) => {
    e.preventDefault();
    const f = e.target;
    act("navigate", { robot: f.robot.value, job: f.job.value, reset: f.reset.checked, params: f.realtime.checked ? { realtime: true } : {} });
  };
  $("#vlm-form").onsubmit = (e) => { e.preventDefault(); act("vlm", { site: e.target.site.value }); };
  $("#map").addEventListener("click", (e) => {
    if (!T.frame) return;
    const [x, y] = T.frame.world(e.offsetX, e.offsetY), pick = form.querySelector("[name=pick]:checked");
    form[pick.value].value = `${x.toFixed(2)},${y.toFixed(2)}`;
    if (pick.value === "start") form.querySelector("[name=pick][value=goal]").checked = true;
    mark("map");
  });
  for (const n of ["start", "goal"]) form[n].addEventListener("input", () => mark("map"));
}

// the cell under the pointer: where, its gain level and its dB
function hover(e) {
  const m = T.state.map;
  if (!T.frame || !m) return;
  const [x, y] = T.frame.world(e.offsetX, e.offsetY);
  const i = Math.round((x - m.origin[0]) / m.resolution), j = Math.round((y - m.origin[1]) / m.resolution);
  if (i < 0 || j < 0 || i >= m.nx || j >= m.ny) { $("#hover").textContent = ""; return; }
  const lv = m.levels[j * m.nx + i], db = m.gain_db ? m.gain_db[j * m.nx + i] : null;
  $("#hover").textContent = `(${x.toFixed(2)}, ${y.toFixed(2)}) m · ` +
    (lv < 0 ? "obstacle" : `g ${(lv / 10).toFixed(1)}${db != null ? ` · ${db} dB` : ""}`);
}

$("#map").addEventListener("mousemove", hover);
window.addEventListener("resize", () => mark("map"));
if (new URLSearchParams(location.search).has("static")) loadStatic(); else connect();
