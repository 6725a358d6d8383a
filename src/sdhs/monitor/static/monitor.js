// sdhs monitor page: live (websocket /ws) or replay (/replay/meta.json + /replay/data.bin).
// Read-only: the page only receives. Its state is exposed as window.sdhsMonitor.
"use strict";
(() => {
  const FORCE = ["F_S_S_x", "F_S_S_y", "F_S_S_z"];
  const MOMENT = ["M_S_S_x", "M_S_S_y", "M_S_S_z"];
  const RELPOS = ["p_AB_G_x", "p_AB_G_y", "p_AB_G_z"];
  const CARDAN = ["phi_alpha", "phi_beta", "phi_gamma"];
  const LEG_CMD = [0, 1, 2, 3, 4, 5].map((i) => "leg_cmd_" + i);
  const LEG_ACT = [0, 1, 2, 3, 4, 5].map((i) => "leg_act_" + i);
  const TIMING = [["wake_latency", "wake latency"], ["compute", "compute time"], ["e2e_delay", "end-to-end delay"]];
  const UNIT_TO_US = { _ns: 1e-3, _us: 1, _ms: 1e3, _s: 1e6 };
  const DCU_STATES = ["tracking", "frozen", "done"];
  const LINK_RE = /^link_(.+?)_(received|accepted|lost|duplicated|late|stale|rejected)$/;
  const VIEW_PREFIX = "_view_";
  const LIVE_WINDOW_POINTS = 2000; // per trace: 20 s at the server's 100 Hz history
  const CHART_PERIOD_MS = 50; // charts redraw at up to 20 Hz (slower if a redraw takes longer); values at every message
  const LEGS_PERIOD_MS = 100;
  const VIEW_PERIOD_MS = 500;
  const TABLE_PERIOD_MS = 500;
  const PLOT_CONFIG = { displayModeBar: false, responsive: true, staticPlot: false };

  const M = (window.sdhsMonitor = {
    mode: null, connected: false, updates: 0, chartFlushes: 0, values: {}, latest: {}, status: {},
    faults: [], events: [], hello: null, pose: null, replay: null, errors: [],
  });
  window.addEventListener("error", (e) => M.errors.push(String(e.message)));

  const $ = (id) => document.getElementById(id);
  let signals = {};
  let charts = {};
  let legsReady = false;
  let viewKind = null;
  let viewDirty = false;
  let legsDirty = false;
  let legsDrawn = 0;
  const updTimes = [];

  function fmt(v, digits = 5) {
    if (v === null || v === undefined || Number.isNaN(v)) return "—";
    if (typeof v !== "number") return String(v);
    const a = Math.abs(v);
    if (a !== 0 && (a >= 1e6 || a < 1e-4)) return v.toExponential(digits - 1);
    return v.toPrecision(digits).replace(/(\.\d*?)0+$/, "$1").replace(/\.$/, "");
  }
  function num(v) { return typeof v === "number" && Number.isFinite(v) ? v : null; }
  function esc(s) { return String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]); }

  // ---- layout -----------------------------------------------------------------------------

  function timingTraces() {
    const out = [];
    for (const [q, label] of TIMING) {
      for (const suf in UNIT_TO_US) {
        if (signals[q + suf] !== undefined) { out.push({ col: q + suf, scale: UNIT_TO_US[suf], name: label }); break; }
      }
    }
    return out;
  }

  function panelDefs() {
    const simple = (cols) => cols.filter((c) => signals[c] !== undefined).map((c) => ({ col: c, scale: 1, name: c }));
    return {
      force: { div: "chart-force", ro: "ro-force", traces: simple(FORCE), unit: "N", need: "F_S_S_*" },
      moment: { div: "chart-moment", ro: "ro-moment", traces: simple(MOMENT), unit: "N m", need: "M_S_S_*" },
      relpos: { div: "chart-relpos", ro: "ro-relpos", traces: simple(RELPOS), unit: "m", need: "p_AB_G_*" },
      cardan: { div: "chart-cardan", ro: "ro-cardan", traces: simple(CARDAN), unit: "rad", need: "phi_*" },
      timing: { div: "chart-timing", ro: null, traces: timingTraces(), unit: "µs", need: "wake_latency_*, compute_*, e2e_delay_*" },
    };
  }

  function placeholder(div, text) {
    const el = $(div);
    try { Plotly.purge(el); } catch (e) { /* not a plot */ }
    if (charts) for (const id in charts) if (charts[id].chart && charts[id].chart.el === el) delete charts[id];
    el.innerHTML = '<div class="placeholder">' + esc(text) + "</div>";
  }

  function buildCharts() {
    charts = {};
    const defs = panelDefs();
    const replay = M.mode === "replay";
    for (const id in defs) {
      const d = defs[id];
      if (d.ro) {
        $(d.ro).innerHTML = d.traces.map((t) => `<tr><td>${esc(t.col)}</td><td class="v" data-col="${esc(t.col)}">—</td></tr>`).join("");
      }
      if (!d.traces.length) { placeholder(d.div, "no " + d.need + " columns in the stream"); continue; }
      const chart = new StripChart($(d.div), d.traces.map((t) => t.name), {
        unit: d.unit,
        maxPoints: replay ? Infinity : LIVE_WINDOW_POINTS,
        xRange: replay ? [M.replay.tStart, M.replay.tEnd] : null,
      });
      charts[id] = { chart, traces: d.traces.map((t) => ({ ...t, src: signals[t.col] })) };
    }
    M.charts = charts;
  }

  function addSeries(series) {
    for (const id in charts) {
      const ch = charts[id];
      ch.traces.forEach((tr, k) => {
        const s = series[tr.src];
        if (!s || !s.cols[tr.col]) return;
        const ys = s.cols[tr.col].map((y) => (typeof y === "number" && Number.isFinite(y) ? y * tr.scale : null));
        ch.chart.push(k, s.t, ys);
      });
    }
  }

  function flushCharts() {
    const t0 = performance.now();
    let any = false;
    for (const id in charts) any = charts[id].chart.draw() || any;
    if (legsDirty && t0 - legsDrawn >= LEGS_PERIOD_MS) { updateLegs(); legsDirty = false; legsDrawn = t0; }
    if (any) M.chartFlushes++;
    M.flushMs = performance.now() - t0;
  }

  // ---- legs ---------------------------------------------------------------------------------

  function buildLegs() {
    const has = LEG_CMD.concat(LEG_ACT).some((c) => signals[c] !== undefined);
    const ro = $("ro-legs");
    if (!has) {
      legsReady = false;
      ro.innerHTML = "";
      placeholder("chart-legs", "no leg_cmd_0..5 / leg_act_0..5 columns in the stream");
      return;
    }
    const stroke = M.hello.stroke;
    const shapes = [];
    let range;
    if (stroke) {
      for (const y of stroke) shapes.push({ type: "line", xref: "paper", x0: 0, x1: 1, y0: y, y1: y, line: { color: "#c62828", dash: "dash", width: 1.5 } });
      const pad = 0.08 * (stroke[1] - stroke[0]);
      range = [stroke[0] - pad, stroke[1] + pad];
    }
    const x = [0, 1, 2, 3, 4, 5].map((i) => "leg " + i);
    const el = $("chart-legs");
    el.innerHTML = "";
    Plotly.newPlot(el, [
      { x, y: [null, null, null, null, null, null], name: "commanded", type: "bar", marker: { color: "#5b8def" } },
      { x, y: [null, null, null, null, null, null], name: "actual", type: "bar", marker: { color: "#f0a030" } },
    ], {
      barmode: "group", margin: { l: 55, r: 10, t: 6, b: 30 }, legend: { orientation: "h", y: 1.12 },
      yaxis: { title: { text: "m" }, range, autorange: !range }, shapes,
      annotations: stroke ? [{ xref: "paper", x: 1, y: stroke[1], text: "stroke max " + fmt(stroke[1], 4), showarrow: false, yanchor: "bottom", xanchor: "right", font: { size: 10, color: "#c62828" } },
        { xref: "paper", x: 1, y: stroke[0], text: "stroke min " + fmt(stroke[0], 4), showarrow: false, yanchor: "top", xanchor: "right", font: { size: 10, color: "#c62828" } }] : [],
    }, PLOT_CONFIG);
    ro.innerHTML = "<tr><td>leg</td><td class='v'>cmd</td><td class='v'>act</td><td class='v'>cmd - act</td></tr>" +
      [0, 1, 2, 3, 4, 5].map((i) => `<tr><td>${i}</td><td class="v" data-col="leg_cmd_${i}">—</td><td class="v" data-col="leg_act_${i}">—</td><td class="v" data-diff="${i}">—</td></tr>`).join("") +
      `<tr><td colspan="4" class="sub">stroke limits: ${stroke ? fmt(stroke[0]) + " .. " + fmt(stroke[1]) + " m" : "not given by the stream"}</td></tr>`;
    legsReady = true;
  }

  function updateLegs() {
    if (!legsReady) return;
    const v = M.values;
    Plotly.restyle($("chart-legs"), { y: [LEG_CMD.map((c) => num(v[c])), LEG_ACT.map((c) => num(v[c]))] }, [0, 1]);
  }

  // ---- 3D view ------------------------------------------------------------------------------

  function webglAvailable() {
    try { const c = document.createElement("canvas"); return !!(c.getContext("webgl") || c.getContext("experimental-webgl")); } catch (e) { return false; }
  }

  function byAngle(pts) {
    let cy = 0, cz = 0;
    for (const p of pts) { cy += p[1] / pts.length; cz += p[2] / pts.length; }
    const s = pts.slice().sort((a, b) => Math.atan2(a[2] - cz, a[1] - cy) - Math.atan2(b[2] - cz, b[1] - cy));
    s.push(s[0]);
    return s;
  }
  const col = (pts, k) => pts.map((p) => (p === null ? null : p[k]));

  function build3d() {
    const plat = M.hello.platform;
    const el = $("chart-3d");
    el.innerHTML = "";
    if (!plat || !plat.base_G) { placeholder("chart-3d", "no platform geometry"); viewKind = null; return; }
    const base = byAngle(plat.base_G);
    viewKind = webglAvailable() ? "3d" : "2d";
    const have = ["p_GP_G_x", "p_GP_G_y", "p_GP_G_z"].concat(CARDAN).every((c) => signals[c] !== undefined);
    $("view-origin").textContent = "joint layout: " + plat.origin + (have ? "" : " — no p_GP_G_* / phi_* columns: plate pose unknown") +
      (viewKind === "2d" ? " — no WebGL: side view (x_G up, y_G across)" : "");
    if (viewKind === "3d") {
      const tr = (name, color, width, mode = "lines") => ({ type: "scatter3d", mode, name, x: [], y: [], z: [], line: { color, width }, marker: { size: 3, color } });
      const b = tr("base", "#555", 5);
      b.x = col(base, 0); b.y = col(base, 1); b.z = col(base, 2);
      Plotly.newPlot(el, [b, tr("plate", "#2962ff", 6), tr("legs", "#f57c00", 4), tr("probe axis", "#c62828", 6), tr("P", "#000", 1, "markers")], {
        margin: { l: 0, r: 0, t: 0, b: 0 }, showlegend: true, legend: { orientation: "h", y: 1.05, font: { size: 10 } },
        scene: { aspectmode: "data", camera: { up: { x: 1, y: 0, z: 0 }, eye: { x: 0.5, y: 1.9, z: 0.9 } },
          xaxis: { title: { text: "x_G" } }, yaxis: { title: { text: "y_G" } }, zaxis: { title: { text: "z_G" } } },
        uirevision: "keep",
      }, PLOT_CONFIG);
    } else {
      const tr = (name, color, width, mode = "lines") => ({ type: "scatter", mode, name, x: [], y: [], line: { color, width }, marker: { size: 6, color } });
      const b = tr("base", "#555", 3);
      b.x = col(base, 1); b.y = col(base, 0);
      Plotly.newPlot(el, [b, tr("plate", "#2962ff", 3), tr("legs", "#f57c00", 2), tr("probe axis", "#c62828", 3), tr("P", "#000", 1, "markers")], {
        margin: { l: 45, r: 10, t: 6, b: 30 }, legend: { orientation: "h", y: 1.1, font: { size: 10 } },
        xaxis: { title: { text: "y_G (m)" }, scaleanchor: "y" }, yaxis: { title: { text: "x_G (m)" } }, uirevision: "keep",
      }, PLOT_CONFIG);
    }
  }

  function update3d() {
    const pose = M.pose;
    if (!viewKind || !pose) return;
    const base = M.hello.platform.base_G;
    const plate = byAngle(pose.plate_G);
    const legs = [];
    for (let i = 0; i < 6; i++) legs.push(base[i], pose.plate_G[i], null);
    const probe = [pose.P_G, pose.probe_tip_G];
    const P = [pose.P_G];
    const sets = [plate, legs, probe, P];
    if (viewKind === "3d") {
      Plotly.restyle($("chart-3d"), { x: sets.map((s) => col(s, 0)), y: sets.map((s) => col(s, 1)), z: sets.map((s) => col(s, 2)) }, [1, 2, 3, 4]);
    } else {
      Plotly.restyle($("chart-3d"), { x: sets.map((s) => col(s, 1)), y: sets.map((s) => col(s, 0)) }, [1, 2, 3, 4]);
    }
  }

  // ---- values, cards, tables ----------------------------------------------------------------

  function renderValues() {
    const v = M.values;
    for (const el of document.querySelectorAll("td[data-col]")) el.textContent = fmt(v[el.dataset.col]);
    for (const el of document.querySelectorAll("td[data-diff]")) {
      const i = el.dataset.diff, c = num(v["leg_cmd_" + i]), a = num(v["leg_act_" + i]);
      el.textContent = c !== null && a !== null ? fmt(c - a, 3) : "—";
    }
    const ro = $("ro-timing");
    const rows = [];
    for (const [q, label] of TIMING) {
      for (const suf in UNIT_TO_US) {
        if (v[q + suf] !== undefined) { rows.push(`<tr><td>${label} (${q + suf})</td><td class="v">${fmt(num(v[q + suf]) === null ? null : v[q + suf] * UNIT_TO_US[suf])} µs</td></tr>`); break; }
      }
    }
    for (const c of ["overruns", "overrun_count", "ticks_skipped", "skipped_ticks"]) {
      if (v[c] !== undefined) rows.push(`<tr><td>${c}</td><td class="v">${fmt(v[c])}</td></tr>`);
    }
    ro.innerHTML = rows.join("");
    $("sim-time").textContent = num(v.t) !== null ? v.t.toFixed(3) : "—";
    renderCards();
    legsDirty = true;
  }

  function lastEvent(kind) {
    for (let i = M.events.length - 1; i >= 0; i--) if (M.events[i].payload && M.events[i].payload.kind === kind) return M.events[i].payload;
    return null;
  }

  function setCard(id, text, cls) {
    const el = $(id);
    el.textContent = text;
    el.className = "big" + (cls ? " " + cls : "");
  }

  function renderCards() {
    const v = M.values, h = M.hello || {};
    let phase = null;
    if (num(v.phase) !== null) {
      const names = h.phase_names || [];
      phase = names[Math.round(v.phase)] || "code " + fmt(v.phase);
    } else {
      const ev = lastEvent("phase");
      if (ev) phase = String(ev.phase || ev.name || "");
    }
    setCard("phase", phase || "—", phase && (h.failure_phases || []).includes(phase) ? "bad" : "");
    $("phase-sub").textContent = num(v.phase) !== null ? "phase = " + fmt(v.phase) : "";
    let cap = null;
    if (num(v.captured) !== null) cap = v.captured >= 0.5;
    else if (phase) cap = (h.captured_phases || []).includes(phase);
    setCard("capture", cap === null ? "—" : cap ? "captured" : "not captured", cap ? "ok" : "");
    $("capture-sub").textContent = num(v.latch_closure) !== null ? "latch closure " + fmt(v.latch_closure * 100, 3) + " %" : "";
    if (num(v.platform_state) !== null) {
      const name = (h.platform_state_names || [])[Math.round(v.platform_state)] || "code " + fmt(v.platform_state);
      setCard("platform-state", name, name === "fault" ? "bad" : "");
    } else setCard("platform-state", "—");
    if (num(v.platform_fault_bits) !== null) {
      const bits = Math.round(v.platform_fault_bits);
      const names = Object.entries(h.fault_bits || {}).filter(([b]) => bits & Number(b)).map(([, n]) => n);
      $("platform-faults").textContent = bits ? "faults: " + names.join(", ") : "no fault bits";
    } else $("platform-faults").textContent = "";
    if (num(v.dcu_state) !== null) setCard("dcu-state", DCU_STATES[Math.round(v.dcu_state)] || "code " + fmt(v.dcu_state), v.dcu_state >= 0.5 && v.dcu_state < 1.5 ? "bad" : "");
    else setCard("dcu-state", "—");
    const parts = [];
    const ov = v.overruns !== undefined ? v.overruns : v.overrun_count;
    if (ov !== undefined) parts.push("overruns " + fmt(ov));
    for (const [q, label] of TIMING) for (const suf in UNIT_TO_US) if (num(v[q + suf]) !== null) { parts.push(label + " " + fmt(v[q + suf] * UNIT_TO_US[suf], 4) + " µs"); break; }
    if (M.mode === "replay" && M.replay) {
      const s = M.replay.meta.summary || {};
      if (s.realtime_factor !== undefined) parts.push("realtime factor " + fmt(s.realtime_factor, 3));
      if (s.us_per_step !== undefined) parts.push(fmt(s.us_per_step, 4) + " µs/step");
      for (const k of ["overruns", "ticks_skipped"]) if (s[k] !== undefined) parts.push(k + " " + fmt(s[k]));
    }
    $("loop-summary").innerHTML = parts.map(esc).join("<br>") || "—";
  }

  function renderFaults() {
    const list = M.mode === "replay" ? (M.replay ? M.replay.visibleFaults : []) : M.faults;
    const isFault = (f) => f.severity === undefined || f.severity === null || f.severity >= 2;
    const rows = list.slice(-200).reverse().map((f) => `<tr class="${isFault(f) ? "fault" : "alarm"}"><td class="n">${f.t === null || f.t === undefined ? "—" : Number(f.t).toFixed(3)}</td><td>${esc(f.source || "")}</td><td>${isFault(f) ? "" : "alarm: "}${esc(f.reason)}</td></tr>`);
    $("faults").querySelector("tbody").innerHTML = rows.join("") || '<tr><td colspan="3" class="sub">no faults</td></tr>';
    const banner = $("fault-banner");
    const faults = list.filter(isFault);
    const f = faults.length ? faults[faults.length - 1] : list[list.length - 1];
    if (f) {
      banner.textContent = (isFault(f) ? "FAULT" : "ALARM") + (f.t !== null && f.t !== undefined ? " at t = " + Number(f.t).toFixed(3) + " s" : "") + (f.source ? " [" + f.source + "]" : "") + ": " + f.reason;
      banner.classList.toggle("alarm", !isFault(f));
      banner.classList.remove("hidden");
    } else banner.classList.add("hidden");
  }

  function renderEvents() {
    $("events").innerHTML = M.events.slice(-100).reverse().map((e) => `<li>[${esc(e.source)}] ${esc(JSON.stringify(e.payload))}</li>`).join("") ||
      `<li class="sub">${M.mode === "replay" ? "a results folder keeps no events (faults: summary.json)" : "no events yet"}</li>`;
  }

  function linkRows() {
    const links = {};
    const v = M.values;
    for (const c in v) {
      const m = LINK_RE.exec(c);
      if (m) (links[m[1]] = links[m[1]] || {})[m[2]] = v[c];
    }
    if (M.mode === "replay" && M.replay) for (const [name, d] of Object.entries(M.replay.meta.links || {})) links[name] = d;
    for (const [src, st] of Object.entries(M.status || {})) if (st.link) links["telemetry " + st.name + " → monitor"] = st.link;
    return links;
  }

  function renderTables() {
    const links = linkRows();
    const names = Object.keys(links);
    $("links").innerHTML = names.length ? "<tr><th>link</th><th>received</th><th>lost</th><th>loss</th><th>late</th><th>dup</th><th>stale</th><th>rejected</th></tr>" +
      names.map((n) => {
        const d = links[n];
        const rej = typeof d.rejected === "object" && d.rejected !== null ? Object.values(d.rejected).reduce((a, b) => a + b, 0) : d.rejected;
        const base = (num(d.accepted) !== null ? d.accepted : num(d.received) || 0) + (num(d.lost) || 0);
        const loss = num(d.lost) !== null && base > 0 ? fmt((100 * d.lost) / base, 3) + " %" : "—";
        return `<tr><td>${esc(n)}</td><td class="n">${fmt(d.received)}</td><td class="n">${fmt(d.lost)}</td><td class="n">${loss}</td><td class="n">${fmt(d.late)}</td><td class="n">${fmt(d.duplicated)}</td><td class="n">${fmt(d.stale)}</td><td class="n">${fmt(rej)}</td></tr>`;
      }).join("") : '<tr><td class="sub">no link counters (link_&lt;name&gt;_&lt;counter&gt; columns)</td></tr>';
    if (M.mode === "live") {
      const st = Object.entries(M.status || {});
      // each unit's own loop timing (the same column names in several sources: shown per source here)
      const own = (src, q) => {
        const info = M.hello && M.hello.sources && M.hello.sources[src];
        const row = M.latest[src];
        if (!info || !row) return null;
        for (const suf in UNIT_TO_US) { const i = info.columns.indexOf(q + suf); if (i >= 0 && num(row[i]) !== null) return row[i] * UNIT_TO_US[suf]; }
        return null;
      };
      const ownCol = (src, names) => {
        const info = M.hello && M.hello.sources && M.hello.sources[src];
        const row = M.latest[src];
        if (!info || !row) return null;
        for (const c of names) { const i = info.columns.indexOf(c); if (i >= 0) return row[i]; }
        return null;
      };
      $("sources").innerHTML = "<tr><th>source</th><th>frames</th><th>rate (Hz)</th><th>age (ms)</th><th>transit (µs) now / max 1 s</th><th>sample→publish (µs)</th><th>wake (µs)</th><th>compute (µs)</th><th>overruns</th></tr>" +
        st.map(([src, s]) => `<tr><td>${esc(s.name)}</td><td class="n">${fmt(s.frames)}</td><td class="n">${fmt(s.rate_hz, 4)}</td><td class="n">${fmt(s.age_ms, 3)}</td><td class="n">${fmt(s.transit_us, 3)} / ${fmt(s.transit_max_us, 3)}</td><td class="n">${fmt(s.origin_delay_us, 4)}</td>` +
          `<td class="n">${fmt(own(src, "wake_latency"), 4)}</td><td class="n">${fmt(own(src, "compute"), 4)}</td><td class="n">${fmt(ownCol(src, ["overruns", "overrun_count"]))}</td></tr>`).join("") +
        (st.length ? "" : `<tr><td colspan="9" class="sub">waiting for ${esc((M.hello && M.hello.publishers || []).join(", ") || "publishers")}</td></tr>`);
    } else if (M.replay) {
      const r = M.replay;
      $("sources").innerHTML = `<tr><th>results folder</th><th>rows</th><th>stride</th></tr><tr><td>${esc(r.meta.run_dir)}</td><td class="n">${r.meta.rows_total}</td><td class="n">${r.meta.stride}</td></tr>`;
    }
    const box = $("all-columns");
    if ($("all-columns-box").open && M.hello) {
      const parts = [];
      for (const [src, info] of Object.entries(M.hello.sources || {})) {
        parts.push(`<div class="src">${esc(info.name)}</div>`);
        const vals = M.latest[src] || [];
        info.columns.forEach((c, i) => { if (!c.startsWith(VIEW_PREFIX)) parts.push(`<div>${esc(c)}<span class="v">${fmt(vals[i], 6)}</span></div>`); });
      }
      box.innerHTML = parts.join("");
    }
  }

  function onHello(h) {
    M.hello = h;
    signals = h.signals || {};
    buildCharts();
    buildLegs();
    build3d();
    renderValues();
    renderTables();
  }

  function countUpdate() {
    M.updates++;
    const now = performance.now();
    updTimes.push(now);
    while (updTimes.length && updTimes[0] < now - 2000) updTimes.shift();
    $("upd-count").textContent = M.updates;
    $("upd-rate").textContent = (updTimes.length / 2).toFixed(0);
  }

  // ---- live ---------------------------------------------------------------------------------

  function onUpdate(m) {
    M.values = m.values;
    M.latest = m.latest;
    M.status = m.status;
    if (m.pose) { M.pose = m.pose; viewDirty = true; }
    addSeries(m.series);
    if (m.faults.length) { M.faults.push(...m.faults); if (M.faults.length > 1000) M.faults.splice(0, M.faults.length - 1000); renderFaults(); }
    if (m.events.length) { M.events.push(...m.events); if (M.events.length > 500) M.events.splice(0, M.events.length - 500); renderEvents(); }
    renderValues();
    countUpdate();
  }

  function setConn(on, text) {
    M.connected = on;
    const el = $("conn");
    el.textContent = text || (on ? "connected" : "disconnected");
    el.className = "badge " + (on ? "on" : "off");
  }

  function connectLive() {
    const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
    ws.onopen = () => { M.faults = []; M.events = []; setConn(true); }; // the server sends its whole fault log to a new connection
    ws.onclose = () => { setConn(false); setTimeout(connectLive, 1000); };
    ws.onmessage = (ev) => {
      const m = JSON.parse(ev.data);
      if (m.type === "hello") { onHello(m); renderFaults(); renderEvents(); } else if (m.type === "update") onUpdate(m);
    };
  }

  // ---- replay -------------------------------------------------------------------------------

  function bisect(t, x) {
    let lo = 0, hi = t.length - 1;
    if (x < t[0]) return 0;
    while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (t[mid] <= x) lo = mid; else hi = mid - 1; }
    return lo;
  }

  function replayRows(a, b) {
    const R = M.replay, cols = {};
    for (const c of R.chartCols) cols[c] = Array.from(R.cols[c].subarray(a, b + 1));
    return { 0: { t: Array.from(R.cols.t.subarray(a, b + 1)), cols } };
  }

  function renderReplay(force) {
    const R = M.replay;
    const i = bisect(R.cols.t, R.t);
    if (i !== R.shown || force) {
      if (R.shown >= 0 && i > R.shown) addSeries(replayRows(R.shown + 1, i));
      else { buildCharts(); addSeries(replayRows(0, i)); }
      R.shown = i;
      const v = {}, row = [];
      for (const c of R.meta.columns) { const x = R.cols[c][i]; v[c] = Number.isFinite(x) ? x : null; row.push(v[c]); }
      M.values = v;
      M.latest = { 0: row };
      if (R.cols[VIEW_PREFIX + "plate_0_x"] && Number.isFinite(R.cols[VIEW_PREFIX + "plate_0_x"][i])) {
        const P = (k) => ["x", "y", "z"].map((a) => R.cols[VIEW_PREFIX + k + "_" + a][i]);
        M.pose = { plate_G: [0, 1, 2, 3, 4, 5].map((j) => P("plate_" + j)), P_G: ["p_GP_G_x", "p_GP_G_y", "p_GP_G_z"].map((c) => R.cols[c][i]), probe_tip_G: P("probe_tip") };
        viewDirty = true;
      }
      R.visibleFaults = R.meta.faults.filter((f) => f.t === null || f.t === undefined || f.t <= R.cols.t[i]);
      renderFaults();
      renderValues();
      if (!R.playing) renderTables();
      countUpdate();
    }
    $("cursor").value = String(R.t);
    $("cursor-time").textContent = R.t.toFixed(3);
  }

  function setPlaying(on) {
    const R = M.replay;
    if (on && R.t >= R.tEnd) { R.t = R.tStart; }
    R.playing = on;
    R.lastWall = R.clock();
    $("play").textContent = on ? "Pause" : "Play";
    $("replay-hint").textContent = on
      ? `playing at ${R.speed}× — Pause to stop, drag the cursor to jump`
      : (R.t >= R.tEnd ? "at the end — Play starts again from the beginning" : "paused — Play, or drag the cursor to a time");
  }

  function replayTick() {
    const R = M.replay;
    const now = R.clock();
    if (R.playing) {
      R.t = Math.min(R.t + ((now - R.lastWall) / 1000) * R.speed, R.tEnd);
      if (R.t >= R.tEnd) setPlaying(false);
    }
    R.lastWall = now;
    renderReplay(false);
  }

  async function startReplay() {
    const meta = await (await fetch("/replay/meta.json")).json();
    const buf = await (await fetch("/replay/data.bin")).arrayBuffer();
    const n = meta.rows;
    const cols = {};
    meta.columns.forEach((c, j) => { cols[c] = new Float64Array(buf, j * n * 8, n); });
    meta.signals = {};
    for (const c of meta.columns) if (!c.startsWith(VIEW_PREFIX)) meta.signals[c] = "0";
    const R = (M.replay = { meta, cols, n, tStart: meta.t_start, tEnd: meta.t_end, t: meta.t_start, shown: -1, playing: false, speed: meta.speed, lastWall: performance.now(), visibleFaults: [], chartCols: [] });
    R.clock = () => performance.now(); // the replay's wall clock (ms), replaceable
    R.tick = replayTick;
    R.play = () => setPlaying(true);
    R.pause = () => setPlaying(false);
    R.seek = (t) => { R.t = Math.max(R.tStart, Math.min(R.tEnd, t)); renderReplay(false); };
    $("replay-bar").classList.remove("hidden");
    const cur = $("cursor");
    cur.min = String(meta.t_start);
    cur.max = String(meta.t_end);
    $("cursor-end").textContent = meta.t_end.toFixed(3);
    const sp = $("speed");
    const speeds = Array.from(new Set([0.1, 0.25, 0.5, 1, 2, 5, 10, 20, meta.speed])).sort((a, b) => a - b);
    sp.innerHTML = speeds.map((s) => `<option value="${s}"${s === meta.speed ? " selected" : ""}>${s}×</option>`).join("");
    sp.addEventListener("change", () => { R.speed = parseFloat(sp.value); setPlaying(R.playing); });
    $("play").addEventListener("click", () => setPlaying(!R.playing));
    cur.addEventListener("input", () => { R.t = parseFloat(cur.value); renderReplay(false); });
    const s = meta.summary || {};
    $("run-info").textContent = (meta.name || "") + (s.end ? " — end: " + (s.end.reason || "") : "") + (meta.stride > 1 ? ` — every ${meta.stride}th row of ${meta.rows_total}` : "");
    onHello(meta);
    R.chartCols = Array.from(new Set(Object.values(charts).flatMap((ch) => ch.traces.map((t) => t.col))));
    renderReplay(true);
    setPlaying(meta.autoplay !== false); // a replay plays when it opens (sdhs monitor --paused: it waits)
    setInterval(replayTick, 50);
  }

  // ---- start --------------------------------------------------------------------------------

  async function start() {
    const cfg = await (await fetch("/config.json")).json();
    M.mode = cfg.mode;
    $("mode").textContent = cfg.mode;
    // adaptive: the next redraw waits at least 1.5 times what the last one took, so a slow
    // machine draws less often but stays responsive (the values still update at every message)
    const chartLoop = () => { flushCharts(); setTimeout(chartLoop, Math.max(CHART_PERIOD_MS, 1.5 * (M.flushMs || 0))); };
    setTimeout(chartLoop, CHART_PERIOD_MS);
    setInterval(() => { if (viewDirty) { viewDirty = false; const t0 = performance.now(); update3d(); M.viewMs = performance.now() - t0; } }, VIEW_PERIOD_MS);
    setInterval(renderTables, TABLE_PERIOD_MS);
    renderFaults();
    renderEvents();
    if (cfg.mode === "replay") { setConn(true, "results folder"); await startReplay(); } else connectLive();
  }
  start().catch((e) => { M.errors.push(String(e)); setConn(false, "error: " + e); });
})();
