// The experimenter console's page: reads the console's event stream, draws the strips and the
// CAP-zeta chart on canvases, and sends the experimenter's inputs to the console's API. No library.
"use strict";

const client = Math.random().toString(36).slice(2) + Date.now().toString(36);
const WINDOW_S = 30;            // seconds of history on the strips
let meta = null;
let role = "read-only";
let rows = [];
let last = null;                // the latest state from the stream
let updates = [];               // arrival times of the stream's updates (the page's update rate)
let drawPending = false;

const $ = (id) => document.getElementById(id);

async function api(path, body) {
  const r = await fetch(path, {method: "POST", headers: {"Content-Type": "application/json"},
                               body: JSON.stringify(Object.assign({client}, body || {}))});
  let data = {};
  try { data = await r.json(); } catch (e) { data = {error: `HTTP ${r.status}`}; }
  return {ok: r.ok, status: r.status, data};
}

// -- settings table ---------------------------------------------------------------------------------
function fmt(v, nd) {
  if (v === null || v === undefined) return "–";
  if (typeof v !== "number") return String(v);
  return Number(v.toPrecision(nd || 4)).toString();
}

function specValueText(spec, v) {
  if (spec.kind === "choice") {
    const c = spec.choices.find((c) => c[0] === Math.round(v));
    return c ? `${c[1]}` : fmt(v);
  }
  return fmt(v) + (spec.unit ? ` ${spec.unit}` : "");
}

function buildSettings() {
  const body = document.querySelector("#settings tbody");
  body.innerHTML = "";
  for (const s of meta.settings) {
    const tr = document.createElement("tr");
    tr.id = `row-${s.name}`;
    const range = s.kind === "choice" ? s.choices.map((c) => `${c[0]}: ${c[1]}`).join(", ")
                                      : `${s.lo} … ${s.hi}${s.unit ? " " + s.unit : ""}`;
    let input;
    if (s.kind === "choice") {
      input = `<select id="set-${s.name}">` + s.choices.map((c) => `<option value="${c[0]}">${c[1]}</option>`).join("") + "</select>";
    } else {
      input = `<input id="set-${s.name}" type="text" inputmode="decimal" placeholder="${s.lo} … ${s.hi}">`;
    }
    tr.innerHTML = `<td title="${s.doc}">${s.name}<br><small>${s.owner}</small></td><td class="range">${range}</td>` +
      `<td class="inforce" id="inforce-${s.name}">–</td><td>${input}<div class="err" id="err-${s.name}"></div></td>` +
      `<td><button id="stage-${s.name}" class="stage" data-name="${s.name}">stage</button></td>`;
    body.appendChild(tr);
    const el = tr.querySelector(`#set-${s.name}`);
    if (el.tagName === "INPUT") el.addEventListener("keydown", (e) => { if (e.key === "Enter") stage(s.name); });
    tr.querySelector("button.stage").addEventListener("click", () => stage(s.name));
  }
}

async function stage(name) {
  const el = $(`set-${name}`);
  const raw = el.tagName === "SELECT" ? Number(el.value) : el.value;
  const r = await api("/api/stage", {name, value: raw});
  $(`err-${name}`).textContent = r.ok ? "" : r.data.error;
  $("stage-error").textContent = r.ok ? "" : `refused: ${r.data.error}`;
  if (r.ok) renderStage(r.data.stage);
}

function renderStage(stage) {
  const names = Object.keys(stage || {});
  $("staged").textContent = names.length ? names.map((n) => `${n} = ${fmt(stage[n])}`).join(", ") : "nothing";
  for (const s of meta.settings) $(`row-${s.name}`).classList.toggle("staged", names.includes(s.name));
}

// -- triggers ---------------------------------------------------------------------------------------
const held = {pitch: false, roll: false};
let renewTimer = null;

function sendTriggers() {
  for (const axis of ["pitch", "roll"]) api("/api/trigger", {axis, held: held[axis]});
}

function setupTriggers() {
  for (const btn of document.querySelectorAll("button.trigger")) {
    const axes = btn.dataset.axis === "both" ? ["pitch", "roll"] : [btn.dataset.axis];
    const press = (e) => {
      e.preventDefault();
      if (role !== "control") return;
      for (const a of axes) held[a] = true;
      btn.classList.add("held");
      sendTriggers();
      if (!renewTimer) renewTimer = setInterval(sendTriggers, 200);  // the console releases an unrenewed trigger
    };
    const release = () => {
      if (!btn.classList.contains("held")) return;
      btn.classList.remove("held");
      for (const a of axes) held[a] = false;
      sendTriggers();
      if (!held.pitch && !held.roll && renewTimer) { clearInterval(renewTimer); renewTimer = null; }
    };
    btn.addEventListener("pointerdown", press);
    btn.addEventListener("mousedown", press);
    for (const ev of ["pointerup", "pointerleave", "pointercancel", "mouseup", "mouseleave"]) btn.addEventListener(ev, release);
    window.addEventListener("blur", release);
  }
  $("fault-reset").addEventListener("click", () => api("/api/fault_reset"));
}

// -- the stream -------------------------------------------------------------------------------------
function onState(st) {
  last = st;
  const now = performance.now();
  updates.push(now);
  while (updates.length && updates[0] < now - 1000) updates.shift();
  for (const r of st.rows) rows.push(r);
  const t = st.status.t;
  if (t !== null && rows.length) {
    const t0 = t - WINDOW_S;
    let i = 0;
    while (i < rows.length && rows[i].t < t0) i++;
    if (i) rows = rows.slice(i);
  }
  setRole(st.role);
  renderStatus(st);
  if (!drawPending) { drawPending = true; requestAnimationFrame(drawAll); }
}

function setRole(r) {
  role = r.role;
  const chip = $("role");
  chip.textContent = role === "control" ? "in control" : "READ-ONLY";
  chip.className = "chip " + (role === "control" ? "control" : "readonly");
  const banner = $("readonly-banner");
  banner.hidden = role === "control";
  banner.textContent = role === "control" ? "" : `Read-only: ${r.reason}. This page shows the run but sends nothing.`;
  for (const el of document.querySelectorAll("#side button, #side input, #side select")) el.disabled = role !== "control";
}

function yesno(v) { return v ? "yes" : "no"; }

function setHtml(id, html) {  // only on a change: lists keep their elements (and the reader's scroll)
  const el = $(id);
  if (el.dataset.html !== html) { el.innerHTML = html; el.dataset.html = html; }
}

function renderStatus(st) {
  const s = st.status;
  $("updates-hz").textContent = String(updates.length);
  $("run-time").textContent = s.t === null ? "t = – (waiting for the run)" : `t = ${s.t.toFixed(2)} s` + (s.run_ended ? " (ended)" : "");
  const il = s.interlock;
  if (il) {
    $("interlock-state").textContent = il.state;
    $("interlock-state").className = "st-" + il.state;
    $("interlock-reason").textContent = il.reason;
    $("armed-pitch").textContent = yesno(il.armed_pitch);
    $("armed-roll").textContent = yesno(il.armed_roll);
    $("trigger-pitch").classList.toggle("armed", !!il.armed_pitch);
    $("trigger-roll").classList.toggle("armed", !!il.armed_roll);
  }
  for (const ax of ["elevator", "aileron"]) {
    const a = s.axes[ax];
    $(`active-${ax}`).textContent = yesno(a.active);
    $(`sat-${ax}`).textContent = yesno(a.saturated);
    $(`fault-${ax}`).textContent = yesno(a.fault);
  }
  for (const spec of meta.settings) {
    const v = s.in_force[spec.name];
    setHtml(`inforce-${spec.name}`, (v === undefined ? "–" : specValueText(spec, v)) +
      `<small>${s.in_force_since[spec.name] || ""}</small>`);
  }
  renderStage(st.stage);
  const tr = st.transaction;
  setHtml("transaction", tr ? `#${tr.number} ${tr.names.join(", ")}: <b class="${tr.status === "APPLIED" ? "ok" : (tr.status.startsWith("REJECTED") || tr.status === "NO_ANSWER") ? "bad" : ""}">${tr.status}</b> ${tr.reason}` : "–");
  setHtml("ack-list", s.acks.slice().reverse().map((a) => {
    const cls = a.status === "APPLIED" || a.status === "STAGED" ? "ok" : "bad";
    const val = a.value === null || a.setting === "COMMIT" ? "" : ` = ${fmt(a.value)}`;
    return `<li class="ack" data-setting="${a.setting}" data-status="${a.status}">t ${fmt(a.t)} s · seq ${a.sequence} · ${a.setting}${val}: <span class="${cls}">${a.status}</span> ${a.reason}</li>`;
  }).join(""));
  $("e2e-total").textContent = String(s.e2e_total);
  $("e2e-detail").textContent = Object.entries(s.e2e).map(([m, c]) => `${m}: ` + Object.entries(c).map(([k, n]) => `${k} ${n}`).join(", ")).join("; ");
  const tm = s.timing;
  const part = (name, label) => {
    const x = tm[name];
    return x ? `${label} ${x.hz.toFixed(0)}/s, gap p50 ${fmt(x.p50_gap_ms, 3)} ms, max ${fmt(x.max_gap_ms, 3)} ms` : "";
  };
  $("timing").textContent = [part("SurfaceCmd", "SurfaceCmd"), part("Clock", "lock-step clock")].filter((x) => x && !x.startsWith("lock-step clock 0")).join(" · ");
  $("heartbeats").textContent = Object.entries(s.heartbeats).map(([n, h]) => `${n} ${h.state}`).join(", ");
  setHtml("disengages", s.disengages.map((d) => `<li>t ${fmt(d.t)} s: ${d.reason}</li>`).join(""));
  setHtml("events", s.events.slice().reverse().map((e) => `<li>t ${fmt(e.t)} s · ${e.kind}: ${e.text}</li>`).join(""));
  for (const b of ["trigger-pitch", "trigger-roll"]) {
    const axis = b.split("-")[1];
    if (!held[axis] && st.triggers[axis] === false) $(b).classList.remove("held");
  }
}

// -- drawing ----------------------------------------------------------------------------------------
function canvasCtx(id) {
  const c = $(id);
  const dpr = window.devicePixelRatio || 1;
  const w = c.clientWidth, h = c.clientHeight;
  if (c.width !== Math.round(w * dpr) || c.height !== Math.round(h * dpr)) {
    c.width = Math.round(w * dpr); c.height = Math.round(h * dpr);
  }
  const g = c.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, w, h);
  return {g, w, h};
}

function niceTicks(lo, hi) {  // 3 to 6 round values across [lo, hi]
  const raw = (hi - lo) / 4, mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 2.5, 5, 10].map((m) => m * mag).find((s) => (hi - lo) / s <= 5) || 10 * mag;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9; v += step) out.push(Math.abs(v) < step * 1e-6 ? 0 : v);
  return out;
}

function range(keys, extraPad) {
  let lo = Infinity, hi = -Infinity;
  for (const r of rows) for (const k of keys) {
    const v = r[k];
    if (v !== null && v !== undefined) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  }
  if (!isFinite(lo)) return [-1, 1];
  const pad = Math.max((hi - lo) * 0.08, extraPad || 0.05);
  return [lo - pad, hi + pad];
}

function strip(id, spec) {
  const {g, w, h} = canvasCtx(id);
  const L = 46, R = 6, T = 6, B = 16;
  if (!rows.length) { g.fillStyle = "#888"; g.fillText("waiting for the run's frames", L + 8, h / 2); return; }
  const tEnd = Math.max(rows[rows.length - 1].t, WINDOW_S), tStart = tEnd - WINDOW_S;
  const [ylo, yhi] = range(spec.rangeKeys, spec.minSpan);
  const X = (t) => L + (t - tStart) / WINDOW_S * (w - L - R);
  const Y = (v) => T + (yhi - v) / (yhi - ylo) * (h - T - B);
  // background: shaded spans (servo active, saturation, combined)
  for (const sh of spec.shades || []) {
    g.fillStyle = sh.color;
    let start = null;
    for (let i = 0; i <= rows.length; i++) {
      const on = i < rows.length && rows[i][sh.key];
      if (on && start === null) start = rows[i].t;
      if (!on && start !== null) {  // a flag: a mark along the top; a state: the strip's height
        const x0 = X(start), x1 = X(rows[i - 1].t);
        g.fillRect(x0, T, Math.max(1, x1 - x0), sh.band ? 6 : h - T - B);
        start = null;
      }
    }
  }
  // band between two series
  if (spec.band) {
    g.fillStyle = spec.band.color;
    let pts = [];
    const flush = () => {
      if (pts.length > 1) {
        g.beginPath();
        pts.forEach((p, i) => (i ? g.lineTo(X(p.t), Y(p.hi)) : g.moveTo(X(p.t), Y(p.hi))));
        for (let i = pts.length - 1; i >= 0; i--) g.lineTo(X(pts[i].t), Y(pts[i].lo));
        g.closePath(); g.fill();
      }
      pts = [];
    };
    for (const r of rows) {
      const b = spec.band.get(r);
      if (b) pts.push({t: r.t, lo: b[0], hi: b[1]}); else flush();
    }
    flush();
  }
  // axes
  g.strokeStyle = "#ccc"; g.lineWidth = 1; g.fillStyle = "#555"; g.font = "10px system-ui";
  for (const v of niceTicks(ylo, yhi)) {
    const y = Y(v);
    g.beginPath(); g.moveTo(L, y); g.lineTo(w - R, y); g.stroke();
    g.fillText(fmt(v, 3), 2, y + 3);
  }
  for (let s = Math.ceil(tStart / 5) * 5; s <= tEnd; s += 5) {
    const x = X(s); g.fillText(`${s}s`, x - 8, h - 3);
  }
  for (const ln of spec.lines) {
    g.strokeStyle = ln.color; g.lineWidth = ln.width || 1.5; g.setLineDash(ln.dash || []);
    g.beginPath();
    let pen = false;
    for (const r of rows) {
      const v = r[ln.key];
      if (v === null || v === undefined) { pen = false; continue; }
      const x = X(r.t), y = Y(v);
      if (pen) g.lineTo(x, y); else { g.moveTo(x, y); pen = true; }
    }
    g.stroke();
  }
  g.setLineDash([]);
}

function axisStrip(id, s) {
  strip(id, {
    rangeKeys: [`${s}_cmd`, `${s}_srv`, `${s}_ach`, `${s}_hi`, `${s}_lo`], minSpan: 0.5,
    shades: [{key: `${s}_act`, color: "#e6f4e6"}, {key: `${s}_sat`, color: "rgba(214,39,40,0.35)", band: true},
             {key: `${s}_comb`, color: "rgba(148,103,189,0.6)", band: true}],
    band: {color: "#cfe3f5", get: (r) => (r[`${s}_lo`] !== null && r[`${s}_hi`] !== null ? [r[`${s}_lo`], r[`${s}_hi`]] : null)},
    lines: [{key: `${s}_cmd`, color: "#1f77b4"}, {key: `${s}_srv`, color: "#ff7f0e", width: 1}, {key: `${s}_ach`, color: "#2ca02c"}],
  });
}

function drawCapZeta() {
  const {g, w, h} = canvasCtx("capzeta");
  const L = 40, R = 8, T = 8, B = 24;
  const cmin = Math.log10(0.01), cmax = Math.log10(20), zmin = 0, zmax = 2.2;
  const X = (z) => L + (z - zmin) / (zmax - zmin) * (w - L - R);
  const Y = (c) => T + (cmax - Math.log10(c)) / (cmax - cmin) * (h - T - B);
  const lim = meta.levels[meta.category];
  g.fillStyle = "#fde2e1"; g.fillRect(L, T, w - L - R, h - T - B);                         // Level 3 and worse
  g.fillStyle = "#fff2c6"; g.fillRect(X(meta.level3_zeta_min), T, w - R - X(meta.level3_zeta_min), h - T - B);  // Level 3
  const rect = (lv, color) => {
    const [[c0, c1], [z0, z1]] = lim[lv];
    g.fillStyle = color; g.fillRect(X(z0), Y(c1), X(z1) - X(z0), Y(c0) - Y(c1));
    g.strokeStyle = "#444"; g.strokeRect(X(z0), Y(c1), X(z1) - X(z0), Y(c0) - Y(c1));
    g.fillStyle = "#333"; g.fillText(`Level ${lv}`, X(z0) + 4, Y(c1) + 12);
  };
  rect("2", "#e3efd9"); rect("1", "#bfe0b0");
  g.fillStyle = "#555"; g.font = "10px system-ui";
  for (const c of [0.01, 0.1, 1, 10]) { g.fillText(String(c), 4, Y(c) + 3); }
  for (let z = 0; z <= 2.0001; z += 0.5) g.fillText(z.toFixed(1), X(z) - 6, h - 10);
  g.fillText("ζ (short-period damping)", w / 2 - 50, h - 1);
  g.save(); g.translate(10, h / 2 + 20); g.rotate(-Math.PI / 2); g.fillText("CAP [1/(g s²)]", 0, 0); g.restore();
  if (!last) return;
  const f = last.status.in_force, st = last.stage || {};
  const point = (cap, zeta, filled) => {
    if (cap === undefined || zeta === undefined) return;
    g.beginPath(); g.arc(X(zeta), Y(Math.max(cap, 0.011)), 6, 0, 2 * Math.PI);
    g.lineWidth = 2; g.strokeStyle = "#111";
    if (filled) { g.fillStyle = "#1f4e9c"; g.fill(); }
    g.stroke();
  };
  point(f.CAP, f.ZETA_Q, true);
  if (st.CAP !== undefined || st.ZETA_Q !== undefined) point(st.CAP ?? f.CAP, st.ZETA_Q ?? f.ZETA_Q, false);
}

function drawAll() {
  drawPending = false;
  strip("strip-roc", {
    rangeKeys: ["roc", "roc_cmd"], minSpan: 0.5,
    band: {color: "#cfe3f5", get: (r) => (r.roc_cmd !== null && r.band !== null && r.roc_cmd !== undefined ? [r.roc_cmd - r.band, r.roc_cmd + r.band] : null)},
    lines: [{key: "roc_cmd", color: "#1f77b4", dash: [4, 3]}, {key: "roc", color: "#2ca02c", width: 2}],
  });
  strip("strip-q", {rangeKeys: ["q", "qref", "sp"], minSpan: 0.5,
                    lines: [{key: "sp", color: "#888", dash: [4, 3]}, {key: "qref", color: "#1f77b4", width: 1.5},
                            {key: "q", color: "#d62728", width: 2}]});
  axisStrip("strip-de", "de");
  axisStrip("strip-da", "da");
  drawCapZeta();
}

// -- start ------------------------------------------------------------------------------------------
function connect() {
  const es = new EventSource(`/api/stream?client=${client}`);
  es.onopen = () => { $("conn").textContent = "stream open"; };
  es.onmessage = (e) => onState(JSON.parse(e.data));
  es.onerror = () => { $("conn").textContent = "stream lost: retrying"; };
}

async function start() {
  meta = await (await fetch("/api/meta")).json();
  $("mode").textContent = `mode ${meta.mode}`;
  $("category").textContent = meta.category;
  buildSettings();
  setupTriggers();
  $("commit").addEventListener("click", async () => {
    const r = await api("/api/commit");
    $("stage-error").textContent = r.ok ? "" : `not sent: ${r.data.error}`;
  });
  $("clear").addEventListener("click", async () => { const r = await api("/api/clear"); if (r.ok) renderStage({}); });
  const r = await api("/api/claim");
  if (r.ok) setRole(r.data);
  connect();
  window.addEventListener("resize", () => requestAnimationFrame(drawAll));
}

start();
