/* uav-soil mission view: one page for a live flight (WebSocket) and for a replay.
 * Hand-written, no libraries, nothing fetched from outside the agent. The state here mirrors
 * uav_soil/web/_state.py: "init" gives a snapshot, then "tel" and "ev" messages update it. */
"use strict";
(() => {
  const $ = (id) => document.getElementById(id);
  const params = new URLSearchParams(location.search);
  const token = params.get("token") || "";
  const fmt = (v, d = 1) => (typeof v === "number" && isFinite(v) ? v.toFixed(d) : "–");
  const pct = (v) => (typeof v === "number" && isFinite(v) ? Math.round(100 * v) + " %" : "–");
  const LOG_MAX = 250;

  // -- state ---------------------------------------------------------------------------------
  let S = null;
  function fresh(init) {
    gen++;
    return {
      mission: init.mission, mode: init.mode || "live", control: !!init.control,
      tel: {}, phase: init.phase || "connecting", step: 0, status: null,
      scans: [], track: [], log: [], samples: [], soilmap: init.soilmap || null,
      lastImage: -1, lastSoil: null, events: 0,
      cells: (init.cells || []).map((c) => ({...c})), cell: null, cellStep0: 0, sortie: 1,
      exitCode: null, basemap: init.basemap || null, home: null, prevPhase: null,
    };
  }
  function applyTel(m) {
    S.tel = m;
    if (m.phase && !S.status) S.phase = m.phase;
    if (typeof m.step === "number") S.step = Math.max(S.step, m.step);
    const n = m.north_m, e = m.east_m;
    if (typeof n === "number" && typeof e === "number") {
      const last = S.track[S.track.length - 1];
      if (!last || Math.hypot(n - last[1], e - last[2]) > 0.05) S.track.push([m.t, n, e]);
    }
  }
  function applyEv(rec, extra) {
    S.events++;
    const k = rec.event;
    if (k !== "clamped") { S.log.push(rec); if (S.log.length > LOG_MAX) S.log.shift(); }
    if (k === "step") {
      const c = rec.capture || {};
      S.step = rec.step;
      S.lastSoil = rec.soil_fraction;
      S.scans.push([c.north_m, c.east_m, c.height_m, c.yaw_deg, rec.soil_fraction, rec.step,
        !!rec.found, c.index === undefined ? -1 : c.index]);
      if (typeof c.index === "number") S.lastImage = c.index;
      if (rec.found) {
        const g = rec.geo || {}, cell = S.cell;
        if (cell) { cell.status = "found"; cellsChanged++; }
        S.samples.push({north_m: c.north_m, east_m: c.east_m, soil_fraction: rec.soil_fraction,
          step: rec.step, lat: g.lat, lon: g.lon,
          id: cell ? cell.label : `S${S.samples.length + 1}`, cell: cell ? cell.id : null});
      }
    } else if (k === "cell_start") {
      S.cell = cellById(rec.id) || {id: rec.id, label: rec.cell};
      S.cell.status = "flying"; S.cellStep0 = S.step;
      if (typeof rec.sortie === "number") S.sortie = rec.sortie;
      cellsChanged++;
    } else if (k === "cell_end") {
      const cell = cellById(rec.id);
      if (cell && rec.status) cell.status = rec.status;
      for (const sm of S.samples) {
        if (sm.cell === rec.id && typeof rec.lat === "number") { sm.lat = rec.lat; sm.lon = rec.lon; }
      }
      S.cell = null; cellsChanged++;
    } else if (k === "home") {
      S.home = {lat_deg: rec.lat_deg, lon_deg: rec.lon_deg, alt_m: rec.alt_m};
    } else if (k === "end") {
      S.status = rec.status; S.phase = "ended"; S.cell = null;
      S.exitCode = typeof rec.exit_code === "number" ? rec.exit_code : null;
      for (const cell of S.cells) if (cell.status === "pending" || cell.status === "flying") cell.status = "not_visited";
      cellsChanged++;
    } else if (k === "paused") {
      S.prevPhase = rec.phase || S.phase; S.phase = "paused";
    } else if (k === "resumed") {
      if (S.phase === "paused") S.phase = S.prevPhase || "searching";
    }
    if (extra && extra.soilmap) { S.soilmap = extra.soilmap; loadSoilmap(); }
  }
  let cellsChanged = 0;
  function cellById(id) { return S.cells.find((c) => c.id !== null && c.id === id) || null; }
  function apply(m) {
    if (Array.isArray(m.cells)) { S.cells = m.cells.map((c) => ({...c})); cellsChanged++; }
    if (m.basemap) { S.basemap = m.basemap; loadBasemap(); }
    if (m.type === "tel") applyTel(m);
    else if (m.type === "ev") applyEv(m.rec, m);
  }
  function fromSnapshot(init) {
    S = fresh(init);
    S.tel = init.tel || {};
    S.step = init.step || 0;
    S.status = init.status || null;
    S.scans = init.scans || [];
    S.track = init.track || [];
    S.log = init.log || [];
    S.samples = init.samples || [];
    S.events = init.events || 0;
    S.sortie = init.sortie || 1;
    S.exitCode = typeof init.exit_code === "number" ? init.exit_code : null;
    S.home = init.home || null;
    if (init.cell) { S.cell = cellById(init.cell.id); S.cellStep0 = init.cell_step0 || 0; }
    const last = S.scans[S.scans.length - 1];
    if (last) { S.lastImage = last[7]; S.lastSoil = last[4]; }
  }

  // -- map -----------------------------------------------------------------------------------
  const canvas = $("map");
  const ctx = canvas.getContext("2d");
  const view = {cn: 0, ce: 0, s: 4, fitted: false};
  let soilImg = null, soilFor = null, dirty = true, uiDirty = false, frameQueued = false;
  let baseImg = null, baseFor = null;
  function loadBasemap() {
    if (!S.basemap || baseFor === S.basemap.url) return;
    baseFor = S.basemap.url;
    const img = new Image();
    img.onload = () => { baseImg = img; redraw(); };
    img.src = S.basemap.url;
  }
  const css = (name) => getComputedStyle(document.documentElement).getPropertyValue(name).trim();
  function schedule() { if (!frameQueued) { frameQueued = true; requestAnimationFrame(onFrame); } }
  function redraw() { dirty = true; schedule(); }
  function loadSoilmap() {
    if (!S.soilmap || soilFor === S.soilmap.url) return;
    soilFor = S.soilmap.url;
    const img = new Image();
    img.onload = () => { soilImg = img; redraw(); };
    img.src = S.soilmap.url;
  }
  function bounds() {
    const a = S && S.mission && S.mission.area;
    if (a) return [a.north_min_m, a.north_max_m, a.east_min_m, a.east_max_m];
    let b = [-10, 10, -10, 10];
    for (const p of (S ? S.track : [])) {
      b = [Math.min(b[0], p[1]), Math.max(b[1], p[1]), Math.min(b[2], p[2]), Math.max(b[3], p[2])];
    }
    return b;
  }
  function fit() {
    const [n0, n1, e0, e1] = bounds();
    const w = canvas.clientWidth || 800, h = canvas.clientHeight || 600;
    view.cn = (n0 + n1) / 2; view.ce = (e0 + e1) / 2;
    view.s = 0.92 * Math.min(w / Math.max(1, e1 - e0), h / Math.max(1, n1 - n0));
    view.fitted = true; redraw();
  }
  const X = (e) => canvas.clientWidth / 2 + (e - view.ce) * view.s;
  const Y = (n) => canvas.clientHeight / 2 - (n - view.cn) * view.s;
  function poly(c, pts) {
    c.beginPath();
    pts.forEach((p, i) => (i ? c.lineTo(X(p[1]), Y(p[0])) : c.moveTo(X(p[1]), Y(p[0]))));
    c.closePath();
  }
  function mix(a, b, t) {
    const pa = [1, 3, 5].map((i) => parseInt(a.slice(i, i + 2), 16));
    const pb = [1, 3, 5].map((i) => parseInt(b.slice(i, i + 2), 16));
    return pa.map((v, i) => Math.round(v + (pb[i] - v) * t));
  }
  const SCAN0 = "#3d8fd6", SCAN1 = "#ffb000", SAMPLE = "#ff4fd8";
  function gridStep() {
    for (const s of [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000]) if (s * view.s >= 60) return s;
    return 2000;
  }
  // Three layers: the ground (grid, area, true soil map) redrawn when the view changes, the
  // record (scans, track) drawn incrementally, and the live marks on top every frame.
  const ground = document.createElement("canvas"), record = document.createElement("canvas");
  const gctx = ground.getContext("2d"), rctx = record.getContext("2d");
  let layerKey = "", drawnScans = 0, drawnTrack = 0, gen = 0;
  const perf = {frames: 0, drawMs: 0, grounds: 0};
  function drawGround(w, h) {
    const c = gctx, m = S.mission, a = m && m.area;
    c.fillStyle = "#0b1117"; c.fillRect(0, 0, w, h);
    const g = gridStep();
    c.lineWidth = 1; c.strokeStyle = "#17222d"; c.fillStyle = "#4a5b6b";
    c.font = "10px ui-monospace, monospace";
    const eMin = view.ce - w / 2 / view.s, eMax = view.ce + w / 2 / view.s;
    const nMin = view.cn - h / 2 / view.s, nMax = view.cn + h / 2 / view.s;
    c.beginPath();
    for (let e = Math.ceil(eMin / g) * g; e <= eMax; e += g) { c.moveTo(X(e), 0); c.lineTo(X(e), h); }
    for (let n = Math.ceil(nMin / g) * g; n <= nMax; n += g) { c.moveTo(0, Y(n)); c.lineTo(w, Y(n)); }
    c.stroke();
    for (let e = Math.ceil(eMin / g) * g; e <= eMax; e += g) {
      if (X(e) > 110 && X(e) < w - 340) c.fillText(`E${e}`, X(e) + 2, h - 4);
    }
    for (let n = Math.ceil(nMin / g) * g; n <= nMax; n += g) {
      if (Y(n) > 60 && Y(n) < h - 70) c.fillText(`N${n}`, 3, Y(n) - 2);
    }
    const base = baseImg && S.basemap && $("layer-basemap").checked;
    if (base) {
      const bm = S.basemap;
      c.save(); c.imageSmoothingEnabled = true;
      c.drawImage(baseImg, X(bm.east_min_m), Y(bm.north_max_m), bm.width_m * view.s, bm.height_m * view.s);
      c.restore();
    }
    if (a && !base) { poly(c, a.boundary); c.fillStyle = "rgba(64, 128, 84, 0.16)"; c.fill(); }
    if (soilImg && S.soilmap && $("layer-soil").checked) {
      const sm = S.soilmap;
      c.save(); c.globalAlpha = 0.55; c.imageSmoothingEnabled = view.s < 6;
      c.drawImage(soilImg, X(sm.east_min_m), Y(sm.north_max_m), sm.width_m * view.s, sm.height_m * view.s);
      c.restore();
    }
    if (!a) return;
    for (const cell of S.cells) drawCell(c, cell);
    for (const hole of a.holes || []) {
      poly(c, hole); c.fillStyle = "rgba(11,17,23,.85)"; c.fill();
      c.setLineDash([4, 3]); c.strokeStyle = "#f2b33d"; c.lineWidth = 1.5; c.stroke(); c.setLineDash([]);
    }
    poly(c, a.boundary); c.setLineDash([6, 4]); c.strokeStyle = "#7fd08a"; c.lineWidth = 1.5; c.stroke();
    c.setLineDash([]);
  }
  // a cell in the colour of its status (pending: outline only), its record id at its point
  function drawCell(c, cell) {
    const col = css(`--cell-${cell.status}`) || "#7fd08a";
    for (const ring of cell.rings || []) {
      poly(c, ring);
      if (cell.status !== "pending") { c.globalAlpha = cell.status === "flying" ? 0.22 : 0.34; c.fillStyle = col; c.fill(); c.globalAlpha = 1; }
      c.strokeStyle = col; c.lineWidth = cell.status === "flying" ? 2.5 : 1.2;
      if (cell.status === "skipped") c.setLineDash([3, 3]);
      c.stroke(); c.setLineDash([]);
    }
    if (typeof cell.north_m === "number" && view.s * 20 > 18) {
      c.fillStyle = col; c.font = "bold 11px system-ui, sans-serif";
      c.fillText(cell.label, X(cell.east_m) + 4, Y(cell.north_m) - 4);
    }
  }
  // footprint side = 2 h tan(hfov / 2), turned by the capture heading
  function scanPath(c, sc, k) {
    const [n, e, hh, yaw] = sc;
    if (typeof n !== "number" || typeof e !== "number") return false;
    const side = k * (hh || 0) * view.s;
    c.save(); c.translate(X(e), Y(n)); c.rotate(((yaw || 0) * Math.PI) / 180);
    c.beginPath(); c.rect(-side / 2, -side / 2, side, side); c.restore();
    return true;
  }
  function drawRecord(k) {
    const c = rctx;
    if ($("layer-scans").checked) {
      for (; drawnScans < S.scans.length; drawnScans++) {
        const sc = S.scans[drawnScans];
        if (!scanPath(c, sc, k)) continue;
        const col = mix(SCAN0, SCAN1, Math.max(0, Math.min(1, sc[4] || 0)));
        c.fillStyle = `rgba(${col[0]},${col[1]},${col[2]},0.5)`; c.fill();
        c.lineWidth = 0.6; c.strokeStyle = `rgba(${col[0]},${col[1]},${col[2]},0.9)`; c.stroke();
      }
    }
    if ($("layer-track").checked && S.track.length > 1) {
      c.beginPath();
      const from = Math.max(0, drawnTrack - 1);
      for (let i = from; i < S.track.length; i++) {
        const p = S.track[i];
        if (i === from) c.moveTo(X(p[2]), Y(p[1])); else c.lineTo(X(p[2]), Y(p[1]));
      }
      c.strokeStyle = "rgba(76,194,255,.85)"; c.lineWidth = 1.4; c.lineJoin = "round"; c.stroke();
      drawnTrack = S.track.length;
    }
  }
  function draw() {
    const dpr = window.devicePixelRatio || 1;
    const w = canvas.clientWidth, h = canvas.clientHeight;
    const pw = Math.round(w * dpr), ph = Math.round(h * dpr);
    if (canvas.width !== pw || canvas.height !== ph) { canvas.width = pw; canvas.height = ph; }
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    if (!S) { ctx.fillStyle = "#0b1117"; ctx.fillRect(0, 0, pw, ph); return; }
    if (!view.fitted) fit();
    const m = S.mission;
    const key = [pw, ph, dpr, view.cn, view.ce, view.s, !!soilImg, !!baseImg, cellsChanged, gen,
      $("layer-soil").checked, $("layer-basemap").checked,
      $("layer-scans").checked, $("layer-track").checked].join();
    if (key !== layerKey || S.scans.length < drawnScans || S.track.length < drawnTrack) {
      layerKey = key; drawnScans = 0; drawnTrack = 0;
      for (const cv of [ground, record]) { cv.width = pw; cv.height = ph; }
      gctx.setTransform(dpr, 0, 0, dpr, 0, 0); rctx.setTransform(dpr, 0, 0, dpr, 0, 0);
      drawGround(w, h); perf.grounds++;
    }
    const k = 2 * Math.tan(((m ? m.hfov_deg : 60) * Math.PI) / 360);
    drawRecord(k);
    ctx.drawImage(ground, 0, 0); ctx.drawImage(record, 0, 0);
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const last = S.scans[S.scans.length - 1];
    if (last && $("layer-scans").checked && scanPath(ctx, last, k)) {
      ctx.lineWidth = 2; ctx.strokeStyle = "#ffffff"; ctx.stroke();
    }
    // home
    ctx.strokeStyle = "#d9e3ec"; ctx.lineWidth = 1.5; ctx.strokeRect(X(0) - 5, Y(0) - 5, 10, 10);
    ctx.fillStyle = "#d9e3ec"; ctx.font = "11px system-ui, sans-serif"; ctx.fillText("H", X(0) + 8, Y(0) + 4);
    // samples
    S.samples.forEach((s, i) => {
      const x = X(s.east_m), y = Y(s.north_m);
      ctx.beginPath(); ctx.arc(x, y, 11, 0, 2 * Math.PI); ctx.strokeStyle = SAMPLE; ctx.lineWidth = 2.5; ctx.stroke();
      ctx.beginPath(); ctx.arc(x, y, 3, 0, 2 * Math.PI); ctx.fillStyle = SAMPLE; ctx.fill();
      ctx.font = "bold 12px system-ui, sans-serif"; ctx.fillText(s.id || `S${i + 1}`, x + 14, y - 8);
    });
    // the vehicle, its nose on its heading (north up)
    const t = S.tel;
    if (typeof t.north_m === "number" && typeof t.east_m === "number") {
      const x = X(t.east_m), y = Y(t.north_m), yaw = ((t.yaw_deg || 0) * Math.PI) / 180;
      ctx.save(); ctx.translate(x, y); ctx.rotate(yaw);
      ctx.beginPath(); ctx.moveTo(0, -13); ctx.lineTo(8, 9); ctx.lineTo(0, 5); ctx.lineTo(-8, 9); ctx.closePath();
      ctx.fillStyle = t.armed ? "#ffffff" : "#9aa8b5"; ctx.fill();
      ctx.strokeStyle = "#4cc2ff"; ctx.lineWidth = 2; ctx.stroke();
      ctx.restore();
      ctx.fillStyle = "#d9e3ec"; ctx.font = "11px ui-monospace, monospace";
      ctx.fillText(`${fmt(t.height_m)} m`, x + 12, y + 16);
    }
    // north arrow and scale bar
    ctx.fillStyle = "#d9e3ec"; ctx.strokeStyle = "#d9e3ec"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(w - 26, 58); ctx.lineTo(w - 26, 30); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(w - 26, 24); ctx.lineTo(w - 31, 34); ctx.lineTo(w - 21, 34); ctx.closePath(); ctx.fill();
    ctx.font = "bold 12px system-ui, sans-serif"; ctx.fillText("N", w - 30, 74);
    const sb = gridStep();
    ctx.fillRect(14, h - 44, sb * view.s, 4);
    ctx.font = "11px system-ui, sans-serif"; ctx.fillText(`${sb} m`, 14, h - 50);
  }
  // Frames are drawn on demand only (a message, a resize, a zoom, the replay clock), never
  // in an idle loop: a page that shows a hovering vehicle costs nothing.
  function onFrame(now) {
    frameQueued = false;
    if (RP.playing) replayTick(now);
    if (dirty) {
      dirty = false;
      const t0 = performance.now();
      draw();
      perf.frames++; perf.drawMs += performance.now() - t0;
    }
    if (uiDirty && S) { uiDirty = false; renderStatus(); renderLog(); renderCamera(); }
    if (RP.playing) schedule();
  }
  new ResizeObserver(redraw).observe(canvas);
  let drag = null;
  canvas.addEventListener("mousedown", (ev) => { drag = [ev.clientX, ev.clientY]; canvas.classList.add("dragging"); });
  window.addEventListener("mouseup", () => { drag = null; canvas.classList.remove("dragging"); });
  canvas.addEventListener("mousemove", (ev) => {
    const r = canvas.getBoundingClientRect();
    const e = view.ce + (ev.clientX - r.left - r.width / 2) / view.s;
    const n = view.cn - (ev.clientY - r.top - r.height / 2) / view.s;
    $("cursor").textContent = `N ${n.toFixed(1)} m  E ${e.toFixed(1)} m`;
    if (!drag) return;
    view.ce -= (ev.clientX - drag[0]) / view.s; view.cn += (ev.clientY - drag[1]) / view.s;
    drag = [ev.clientX, ev.clientY]; redraw();
  });
  canvas.addEventListener("mouseleave", () => { $("cursor").textContent = ""; });
  canvas.addEventListener("wheel", (ev) => {
    ev.preventDefault();
    const r = canvas.getBoundingClientRect();
    const px = ev.clientX - r.left - r.width / 2, py = ev.clientY - r.top - r.height / 2;
    const e = view.ce + px / view.s, n = view.cn - py / view.s;
    view.s *= Math.exp(-ev.deltaY * 0.0015);
    view.ce = e - px / view.s; view.cn = n + py / view.s; redraw();
  }, {passive: false});
  canvas.addEventListener("dblclick", fit);
  $("fit").addEventListener("click", fit);
  for (const id of ["layer-basemap", "layer-soil", "layer-scans", "layer-track"]) $(id).addEventListener("change", redraw);

  // -- panels --------------------------------------------------------------------------------
  function logLine(rec) {
    const k = rec.event, r = rec;
    let text = "";
    if (k === "step") text = `step ${r.step}: soil ${pct(r.soil_fraction)} level ${r.level} ${r.found ? "FOUND" : r.reason || ""}`;
    else if (k === "end") text = `end: ${r.status} (exit ${r.exit_code})${r.error ? " " + r.error : ""}`;
    else if (k === "cell_start") text = `cell ${r.cell} (${r.id} of ${S.cells.filter((c) => c.id !== null).length || "?"}): on the way`;
    else if (k === "cell_end") text = `cell ${r.cell}: ${r.status} · ${r.reason || ""}`;
    else if (k === "web_command" || k === "mqtt_command") text = `${k.replace("_", " ")}: ${r.command}${r.accepted ? "" : " (refused)"}`;
    else {
      const rest = Object.entries(r).filter(([x]) => !["t_wall", "t_rel_s", "event"].includes(x))
        .map(([x, v]) => `${x}=${typeof v === "object" ? JSON.stringify(v) : v}`).join(" ");
      text = `${k}${rest ? ": " + rest : ""}`;
    }
    const li = document.createElement("li");
    const cls = rec.found || (k === "end" && r.status === "found") ? "found"
      : /error|lost|timeout|abort|override|disconnected/.test(k) ? "err" : "";
    li.innerHTML = `<span class="t"></span><span class="k ${cls}"></span>`;
    li.firstChild.textContent = `${fmt(r.t_rel_s)}s`;
    li.lastChild.textContent = text;
    li.title = JSON.stringify(r);
    return li;
  }
  let logShown = 0, logFor = null;
  function renderLog() {
    const ol = $("log");
    if (logFor !== S || logShown > S.events) { ol.textContent = ""; logShown = 0; logFor = S; }
    const fresh = S.log.slice(Math.max(0, S.log.length - (S.events - logShown)));
    for (const rec of fresh) ol.prepend(logLine(rec));
    while (ol.childElementCount > LOG_MAX) ol.lastChild.remove();
    logShown = S.events;
    $("events-count").textContent = `${S.events}`;
  }
  let imageShown = null;
  function renderCamera() {
    if (S.lastImage === imageShown) return;
    imageShown = S.lastImage;
    const img = $("cam-image"), mask = $("cam-mask");
    if (S.lastImage < 0) {  // nothing yet: empty frames, not broken images
      img.removeAttribute("src"); mask.removeAttribute("src"); delete img.dataset.index;
      $("cam-note").textContent = "no image yet"; $("cam-caption").textContent = "";
      return;
    }
    const rendered = S.mode === "replay" && RP.images === "rendered";
    // a failed image leaves an empty frame and says why, never broken-image alt text
    const failed = (el) => () => {
      el.removeAttribute("src");
      if (el !== img) return;
      $("cam-note").textContent = S.mode === "replay" ? `image ${imageShown} is not stored in this run`
        : !wsUp ? `image ${imageShown} could not be loaded: the agent has exited`
        : `image ${imageShown} is no longer kept by the agent (it keeps the last 64)`;
    };
    img.onerror = failed(img); mask.onerror = failed(mask);
    img.onload = () => {
      $("cam-note").textContent = rendered
        ? "re-rendered from the true soil map (the run did not store the camera's images)" : "";
    };
    img.src = `/api/image/${S.lastImage}.png`;
    mask.src = `/api/image/${S.lastImage}.png?kind=mask`;
    img.dataset.index = String(S.lastImage);
    $("cam-caption").textContent = `#${S.lastImage} · step ${S.step} · soil ${pct(S.lastSoil)}`;
  }
  function set(id, text, cls) {
    const el = $(id);
    if (el.textContent !== text) el.textContent = text;
    if (el.className !== (cls || "")) el.className = cls || "";
  }
  function renderStatus() {
    const t = S.tel, m = S.mission || {};
    document.body.dataset.phase = S.phase;
    document.body.dataset.step = String(S.step);
    document.body.dataset.status = S.status || "";
    const ph = $("chip-phase");
    ph.textContent = S.status ? S.status : S.phase;
    ph.className = "chip " + (S.status === "found" ? "ok" : S.status ? "warn" : S.phase === "paused" ? "warn" : "");
    set("st-phase", S.phase + (t.paused && S.phase !== "paused" ? " (pause requested)" : ""));
    const sampling = m.scheme && m.scheme !== "single";
    set("st-step", sampling ? `${S.step} in all` : `${S.step} / ${m.max_steps || "–"}`);
    const nCells = S.cells.filter((c) => c.id !== null).length;
    if (!sampling) set("st-cell", "– (one search)");
    else if (S.cell) set("st-cell", `${S.cell.label} · cell ${S.cell.id} of ${nCells} · step ${S.step - S.cellStep0} / ${m.max_steps_per_sample || "–"} · sortie ${S.sortie}`);
    else {
      const done = S.cells.filter((c) => ["sampled", "found", "not_found"].includes(c.status)).length;
      set("st-cell", `${done} of ${nCells} cells done · sortie ${S.sortie}`);
    }
    $("legend-cells").hidden = !S.cells.length;
    $("layer-basemap").parentElement.hidden = !S.basemap;
    set("st-mode", t.mode || "–");
    set("st-armed", t.armed === undefined ? "–" : t.armed ? "armed" : "disarmed", t.armed ? "warned" : "");
    set("st-ne", `${fmt(t.north_m, 2)} / ${fmt(t.east_m, 2)} m`);
    set("st-height", `${fmt(t.height_m, 2)} m`);
    set("st-yaw", `${fmt(t.yaw_deg, 0)}°`);
    set("st-latlon", `${fmt(t.lat, 7)}, ${fmt(t.lon, 7)}`);
    const bat = t.battery_pct;
    set("st-battery", typeof bat === "number" ? `${Math.round(bat)} %` : "–",
      typeof bat === "number" ? (bat < 25 ? "bad" : bat < 40 ? "warned" : "good") : "");
    set("st-soil", pct(S.lastSoil));
    const l = t.link;
    if (l) set("st-link", l.lost ? "LOST" : `${l.state} · hb ${fmt(l.heartbeat_age_s)} s · ${l.received} rx`,
      l.lost ? "bad" : (l.heartbeat_age_s || 0) > 1.5 ? "warned" : "good");
    else set("st-link", S.mode === "replay" ? "replay" : "–");
    const q = t.mqtt;
    if (q) set("st-mqtt", `${q.connected ? "connected" : "disconnected"} · ${q.published} sent · ${q.dropped} dropped`,
      q.connected ? "good" : "bad");
    else set("st-mqtt", "off", "");
    const wp = t.web;
    if (S.mode === "replay") set("st-page", "replay");
    else set("st-page", `${fmt(lastLatency, 0)} ms behind · ${wp ? wp.pages + " page(s) · " + wp.dropped + " dropped" : ""}`);
    $("layer-soil").parentElement.hidden = !S.soilmap;
    const res = $("result");
    if (S.status) {
      res.hidden = false;
      res.className = S.status === "found" ? "found" : "other";
      const sm = S.samples[S.samples.length - 1];
      res.textContent = (S.status === "found" && sm
        ? `found soil at N ${fmt(sm.north_m, 2)} m, E ${fmt(sm.east_m, 2)} m`
        : `flight ended: ${S.status}`) + (S.exitCode !== null ? ` · exit ${S.exitCode}` : "");
      const sub = document.createElement("span"); sub.className = "sub";
      sub.textContent = S.mode === "replay" ? "the run as recorded"
        : `the agent no longer commands the vehicle${wsUp ? "" : " · the agent has exited; telemetry stopped"}`;
      res.appendChild(sub);
    } else res.hidden = true;
    const ol = $("samples");
    if (ol.childElementCount !== S.samples.length) {
      ol.textContent = "";
      S.samples.forEach((s, i) => {
        const li = document.createElement("li");
        li.textContent = `${s.id || "S" + (i + 1)} N ${fmt(s.north_m, 2)} E ${fmt(s.east_m, 2)} · ${pct(s.soil_fraction)}` +
          (typeof s.lat === "number" ? ` · ${s.lat.toFixed(7)}, ${s.lon.toFixed(7)}` : "");
        ol.appendChild(li);
      });
    }
    $("samples-count").textContent = S.samples.length ? String(S.samples.length) : "";
    const live = S.mode === "live" && S.control && !S.status;
    $("btn-pause").disabled = !live || S.phase === "paused" || !!t.paused;
    $("btn-resume").disabled = !live || !(S.phase === "paused" || t.paused);
    $("btn-abort").disabled = !live;
    const note = $("control-note");
    if (S.mode === "replay") set("control-note", "replay: nothing to command.", note.className);
    else if (S.status) set("control-note", `flight over (${S.status}): the agent no longer commands the vehicle.`, "muted small");
    else if (S.control && !note.classList.contains("reply")) {
      set("control-note", "you hold this run's token: commands go to the vehicle.", note.className);
    }
  }
  function render() { dirty = true; uiDirty = true; schedule(); }

  // -- controls ------------------------------------------------------------------------------
  async function command(cmd) {
    const note = $("control-note");
    try {
      const r = await fetch("/api/command", {method: "POST", headers: {"Content-Type": "application/json"},
        body: JSON.stringify({command: cmd, token})});
      const body = await r.json().catch(() => ({}));
      note.textContent = r.ok ? `${cmd}: accepted` : `${cmd}: ${body.error || r.status}`;
    } catch (err) {
      note.textContent = `${cmd}: ${err}`;
    }
    note.classList.add("reply");
  }
  let abortArmed = 0;
  $("btn-pause").addEventListener("click", () => command("pause"));
  $("btn-resume").addEventListener("click", () => command("resume"));
  $("btn-abort").addEventListener("click", () => {
    const b = $("btn-abort");
    if (Date.now() - abortArmed < 4000) {
      abortArmed = 0; b.classList.remove("armed"); b.textContent = "Abort → RTL"; command("abort");
      return;
    }
    abortArmed = Date.now(); b.classList.add("armed"); b.textContent = "Confirm abort";
    setTimeout(() => { if (abortArmed && Date.now() - abortArmed >= 4000) { abortArmed = 0; b.classList.remove("armed"); b.textContent = "Abort → RTL"; } }, 4100);
  });

  // -- live: the WebSocket -------------------------------------------------------------------
  const latencies = [];
  let lastLatency = NaN;
  function conn(text, cls) { const c = $("chip-conn"); c.textContent = text; c.className = "chip " + cls; }
  function onInit(init) {
    if (init.replay) { startReplay(init); return; }
    fromSnapshot(init);
    view.fitted = false;
    loadSoilmap(); loadBasemap();
    $("mission-name").textContent = S.mission ? `· ${S.mission.name} · ${S.mission.method}` : "";
    render();
  }
  let backoff = 250, wsUp = false;
  function connect() {
    const proto = location.protocol === "https:" ? "wss" : "ws";
    const ws = new WebSocket(`${proto}://${location.host}/ws${token ? "?token=" + encodeURIComponent(token) : ""}`);
    ws.onopen = () => { backoff = 250; wsUp = true; conn("connected", "ok"); };
    ws.onmessage = (ev) => {
      const m = JSON.parse(ev.data);
      if (m.type === "init") { onInit(m); return; }
      if (!S || S.mode === "replay") return;
      apply(m);
      if (m.type === "tel" && typeof m.t_wall === "number") {
        // the same clock as the agent's t_wall (performance.timeOrigin drifts from it)
        lastLatency = Date.now() - 1000 * m.t_wall;
        latencies.push(lastLatency); if (latencies.length > 5000) latencies.shift();
      }
      render();
    };
    ws.onclose = () => {
      wsUp = false;
      if (S && S.mode === "replay") return;
      conn(S && S.status ? "agent exited" : "reconnecting", S && S.status ? "warn" : "off");
      if (S) render();
      setTimeout(connect, backoff); backoff = Math.min(5000, backoff * 2);
    };
  }

  // -- replay --------------------------------------------------------------------------------
  const RP = {timeline: [], duration: 0, t: 0, i: 0, playing: false, speed: 5, base: null, last: 0,
    images: null};
  function startReplay(init) {
    document.body.dataset.mode = "replay";
    $("chip-kind").textContent = "REPLAY";
    $("replaybar").hidden = false;
    RP.base = init; RP.timeline = init.replay.timeline; RP.duration = init.replay.duration || 0;
    RP.images = init.replay.images;
    $("mission-name").textContent = init.mission ? `· ${init.mission.name} · ${init.mission.method} · ${init.replay.run}` : "";
    conn("run folder", "ok");
    seek(0);
    view.fitted = false;
    setPlaying(true);
  }
  function seek(t) {
    t = Math.max(0, Math.min(RP.duration, t));
    if (t < RP.t || !S || S.mode !== "replay") {
      S = fresh(RP.base); S.mode = "replay"; RP.i = 0; logFor = null; imageShown = null;
      cellsChanged++; loadSoilmap(); loadBasemap();
    }
    while (RP.i < RP.timeline.length && RP.timeline[RP.i].t <= t) apply(RP.timeline[RP.i++]);
    RP.t = t;
    $("rp-scrub").value = String(RP.duration ? Math.round((1000 * t) / RP.duration) : 0);
    $("rp-time").textContent = `${t.toFixed(1)} / ${RP.duration.toFixed(1)} s`;
    render();
  }
  function setPlaying(on) {
    RP.playing = on && RP.t < RP.duration;
    $("rp-play").textContent = RP.playing ? "❚❚ pause" : "▶ play";
    RP.last = performance.now();
    schedule();
  }
  function replayTick(now) {
    const dt = (Math.max(0, now - RP.last) / 1000) * RP.speed;
    RP.last = now;
    seek(RP.t + dt);
    if (RP.t >= RP.duration) setPlaying(false);
  }
  $("rp-play").addEventListener("click", () => {
    if (!RP.playing && RP.t >= RP.duration) seek(0);
    setPlaying(!RP.playing);
  });
  $("rp-speed").addEventListener("change", (ev) => { RP.speed = Number(ev.target.value) || 1; });
  $("rp-scrub").addEventListener("input", (ev) => { seek((Number(ev.target.value) / 1000) * RP.duration); });
  RP.speed = Number($("rp-speed").value);

  // for scripts and tests: the page's view of the flight
  window.uavView = {
    get state() { return S; }, latencies, perf, get connected() { return wsUp; },
    get replay() { return {t: RP.t, duration: RP.duration, playing: RP.playing}; },
    // where a local point is drawn: the map canvas's pixel, and its colour there
    toCanvas: (n, e) => { const d = window.devicePixelRatio || 1; return [Math.round(X(e) * d), Math.round(Y(n) * d)]; },
    pixel: (n, e) => {
      const d = window.devicePixelRatio || 1;
      return Array.from(ctx.getImageData(Math.round(X(e) * d), Math.round(Y(n) * d), 1, 1).data);
    },
    fit,
    seek, setSpeed: (x) => { RP.speed = x; },
  };
  connect();
})();
