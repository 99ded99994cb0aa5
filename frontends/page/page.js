// The choreographer's tablet page: the stage from above, drawn from the engine's frames, and
// the controls that send it commands. Written here, no framework, no build step.
//
// Messages from the server: "setup" (the show's facts: stage, bones, dancers, modes) on
// connecting and when they change; "frame" (one tick) at the page's rate; "reply" (a
// command's answer, with the id this page gave it). Commands are the control channel's
// requests as JSON: {"cmd": "mode" | "target" | "pause" | "resume" | "tap" | "cue" |
// "gestures", ..., "id": n}.
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);
  const canvas = $("stage");
  const ctx = canvas.getContext("2d");
  const COLOUR = {
    floor: "#1f2128", off: "#14151a", grid: "#343842", bounds: "#c8c8d2", bad: "#f87171",
    performer: "#38bdf8", stale: "#f87171", target: "#facc15", band: "#86efac",
    text: "#e6e6eb", dim: "#8a8fa0", pending: "#ffffff",
  };
  const PULSE = [167, 243, 208];
  const TRAIL_MS = 3000; // how long a trail stays
  const UNITS = { m: "m", s: "s", count: "" };

  // Everything the page knows, readable from the console (and by the tests).
  const state = {
    setup: null, frame: null, prev: null, arrived: 0, interval: 33, frames: 0,
    connected: false, selected: null, pending: null, replies: [], sent: 0,
    chosen: {}, // the parameters this page set for each mode, sent when it is chosen again
  };
  window.duet = state;
  // A link's token leaves the address bar (and the history) as soon as the page has it.
  const stripHash = () => { if (location.hash) history.replaceState(null, "", location.pathname + location.search); };
  stripHash();
  window.addEventListener("hashchange", stripHash);

  // -- where things are on the screen ---------------------------------------------------------
  const view = { scale: 1, cx: 0, cy: 0, right: [1, 0], down: [0, 1], w: 0, h: 0 };

  function layout() {
    const dpr = window.devicePixelRatio || 1;
    const r = canvas.getBoundingClientRect();
    view.w = r.width; view.h = r.height;
    if (canvas.width !== Math.round(r.width * dpr) || canvas.height !== Math.round(r.height * dpr)) {
      canvas.width = Math.round(r.width * dpr);
      canvas.height = Math.round(r.height * dpr);
    }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    if (!state.setup) return;
    // Downstage (the audience) is at the bottom of the screen, stage left on the right.
    const d = state.setup.downstage;
    view.down = [d[0], d[1]];
    view.right = [d[1], -d[0]];
    const [w, depth] = state.setup.stage;
    const spanX = w * Math.abs(view.right[0]) + depth * Math.abs(view.right[1]);
    const spanY = w * Math.abs(view.down[0]) + depth * Math.abs(view.down[1]);
    const top = 64, bottom = 40, side = 40; // room for the status, the labels and the house
    view.scale = Math.max(1e-3, Math.min((r.width - 2 * side) / spanX, (r.height - top - bottom) / spanY));
    view.cx = r.width / 2;
    view.cy = top + (r.height - top - bottom) / 2;
  }

  function toScreen(x, z) {
    const a = x * view.right[0] + z * view.right[1];
    const b = x * view.down[0] + z * view.down[1];
    return [view.cx + view.scale * a, view.cy + view.scale * b];
  }

  function toStage(px, py) {
    const a = (px - view.cx) / view.scale, b = (py - view.cy) / view.scale;
    return [a * view.right[0] + b * view.down[0], a * view.right[1] + b * view.down[1]];
  }

  // -- the connection -------------------------------------------------------------------------
  let ws = null;
  let backoff = 250;
  let failures = 0;
  let nextId = 1;
  const waiting = new Map();

  function connect() {
    const rate = new URLSearchParams(location.search).get("rate");
    const scheme = location.protocol === "https:" ? "wss://" : "ws://";
    ws = new WebSocket(scheme + location.host + "/ws" + (rate ? "?rate=" + encodeURIComponent(rate) : ""));
    ws.onopen = () => { state.connected = true; backoff = 250; failures = 0; };
    ws.onmessage = (m) => receive(JSON.parse(m.data));
    ws.onclose = () => {
      state.connected = false;
      waiting.clear();
      failures += 1;
      if (failures === 3) {
        // Refused again and again: the show's token may have changed (open its new link).
        fetch("/", { cache: "no-store" }).then((r) => { if (r.status === 401) location.reload(); }, () => {});
      }
      setTimeout(connect, backoff);
      backoff = Math.min(backoff * 2, 4000);
    };
  }

  function send(command) {
    if (!ws || ws.readyState !== WebSocket.OPEN) {
      toast("not connected to the show: the command was not sent", true);
      return null;
    }
    const id = nextId++;
    waiting.set(id, command);
    ws.send(JSON.stringify({ ...command, id }));
    state.sent += 1;
    return id;
  }

  function receive(msg) {
    if (msg.t === "setup") {
      state.setup = msg;
      if (state.selected && !msg.dancers.some((d) => d.name === state.selected)) state.selected = null;
      buildControls();
      layout();
    } else if (msg.t === "frame") {
      const now = performance.now();
      if (state.frame && msg.tick !== state.frame.tick) {
        state.interval = 0.8 * state.interval + 0.2 * Math.min(200, Math.max(5, now - state.arrived));
      }
      state.prev = state.frame;
      state.frame = msg;
      state.arrived = now;
      state.frames += 1;
      remember(msg, now);
      settlePending(msg);
      updateControls();
    } else if (msg.t === "reply") {
      const command = waiting.get(msg.id);
      waiting.delete(msg.id);
      state.replies.push({ ...msg, cmd: command ? command.cmd : null });
      if (state.replies.length > 50) state.replies.shift();
      if (!msg.ok) {
        toast("refused: " + msg.error, true);
        if (command && command.cmd === "target") state.pending = null;
      }
    }
  }

  // -- what is drawn --------------------------------------------------------------------------
  const trails = new Map(); // name -> [[x, z, ms]]

  function remember(frame, now) {
    if (state.prev && state.prev.tick === frame.tick) return;
    const add = (name, x, z) => {
      if (!trails.has(name)) trails.set(name, []);
      const t = trails.get(name);
      t.push([x, z, now]);
      while (t.length && now - t[0][2] > TRAIL_MS) t.shift();
    };
    for (const d of frame.dancers) add(d.name, d.root[0], d.root[1]);
    if (frame.performer) add(" performer", frame.performer.pos[0], frame.performer.pos[1]);
  }

  function colourOf(name) {
    const d = state.setup && state.setup.dancers.find((x) => x.name === name);
    return d ? d.colour : state.setup ? state.setup.dancers[0].colour : "#ec4899";
  }

  function addressed(frame) {
    return frame.dancers.find((d) => d.name === state.selected) || frame.dancers[0];
  }

  function line(a, b, colour, width) {
    ctx.strokeStyle = colour; ctx.lineWidth = width;
    ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
  }

  function circle(c, r, colour, width, fill) {
    ctx.beginPath(); ctx.arc(c[0], c[1], Math.max(1, r), 0, 2 * Math.PI);
    if (fill) { ctx.fillStyle = colour; ctx.fill(); } else { ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.stroke(); }
  }

  function label(text, at, colour, align, size) {
    ctx.fillStyle = colour; ctx.font = (size || 13) + "px system-ui, sans-serif";
    ctx.textAlign = align || "left"; ctx.textBaseline = "middle";
    ctx.fillText(text, at[0], at[1]);
  }

  function skeleton(joints, bones, colour, width) {
    const pts = [];
    for (let i = 0; i + 1 < joints.length; i += 2) pts.push(toScreen(joints[i], joints[i + 1]));
    if (bones) for (const [p, j] of bones) if (p < pts.length && j < pts.length) line(pts[p], pts[j], colour, width);
    for (const q of pts) circle(q, 2.5, colour, 0, true);
  }

  function heading(x, z, h, colour) {
    const a = toScreen(x, z), b = toScreen(x + 0.6 * Math.sin(h), z + 0.6 * Math.cos(h));
    line(a, b, colour, 2.5); circle(b, 4, colour, 0, true);
  }

  function cross(c, colour, r) {
    line([c[0] - 10, c[1] - 10], [c[0] + 10, c[1] + 10], colour, 3);
    line([c[0] - 10, c[1] + 10], [c[0] + 10, c[1] - 10], colour, 3);
    if (r) circle(c, r * view.scale, colour, 2);
  }

  function stage(setup, offStage) {
    const [w, d] = setup.stage;
    const corners = [[-w / 2, -d / 2], [w / 2, -d / 2], [w / 2, d / 2], [-w / 2, d / 2]].map((p) => toScreen(p[0], p[1]));
    ctx.fillStyle = COLOUR.floor;
    ctx.beginPath(); corners.forEach((p, i) => (i ? ctx.lineTo(p[0], p[1]) : ctx.moveTo(p[0], p[1]))); ctx.closePath(); ctx.fill();
    const [gx, gz] = setup.grid;
    for (const x of gx) {
      line(toScreen(x, -d / 2), toScreen(x, d / 2), COLOUR.grid, 1);
      const at = toScreen(x, -d / 2);
      label(x.toFixed(0) + " m", [at[0], at[1] - 10], COLOUR.dim, "center", 11);
    }
    for (const z of gz) {
      line(toScreen(-w / 2, z), toScreen(w / 2, z), COLOUR.grid, 1);
      const at = toScreen(-w / 2, z);
      label(z.toFixed(0), [at[0] - 6, at[1]], COLOUR.dim, "right", 11);
    }
    ctx.strokeStyle = offStage ? COLOUR.bad : COLOUR.bounds; ctx.lineWidth = 2;
    ctx.beginPath(); corners.forEach((p, i) => (i ? ctx.lineTo(p[0], p[1]) : ctx.moveTo(p[0], p[1]))); ctx.closePath(); ctx.stroke();
    // Where the audience is, and the sides as the dancers name them.
    const dn = setup.downstage;
    const house = toScreen(dn[0] * (d / 2) + 0, dn[1] * (d / 2));
    label("DOWNSTAGE \u00b7 audience", [house[0], house[1] + 18], COLOUR.target, "center", 13);
    const up = toScreen(-dn[0] * (d / 2), -dn[1] * (d / 2));
    label("upstage", [up[0], up[1] - 24], COLOUR.dim, "center", 12);
    // Stage left and right at the downstage corners, as a theatre's plan marks them.
    const sl = toScreen(dn[1] * (w / 2) + dn[0] * (d / 2), -dn[0] * (w / 2) + dn[1] * (d / 2));
    const sr = toScreen(-dn[1] * (w / 2) + dn[0] * (d / 2), dn[0] * (w / 2) + dn[1] * (d / 2));
    label("SL", [sl[0], sl[1] + 18], COLOUR.dim, "right", 13);
    label("SR", [sr[0], sr[1] + 18], COLOUR.dim, "left", 13);
  }

  function draw() {
    requestAnimationFrame(draw);
    layout();
    ctx.fillStyle = COLOUR.off;
    ctx.fillRect(0, 0, view.w, view.h);
    const setup = state.setup, frame = state.frame;
    if (!setup || !frame) {
      label(state.connected ? "waiting for the engine's first frame" : "connecting to the show",
        [view.w / 2, view.h / 2], COLOUR.dim, "center", 16);
      drawStatus();
      return;
    }
    const now = performance.now();
    const alpha = Math.min(1, Math.max(0, (now - state.arrived) / state.interval));
    const prev = state.prev && state.prev.tick !== frame.tick ? state.prev : null;
    stage(setup, frame.dancers.some((d) => d.off > 0));

    for (const [name, t] of trails) {
      if (t.length < 2) continue;
      ctx.globalAlpha = 0.45;
      ctx.strokeStyle = name === " performer" ? COLOUR.performer : colourOf(name);
      ctx.lineWidth = 2;
      ctx.beginPath();
      t.forEach((p, i) => { const q = toScreen(p[0], p[1]); if (i) ctx.lineTo(q[0], q[1]); else ctx.moveTo(q[0], q[1]); });
      ctx.stroke();
      ctx.globalAlpha = 1;
    }

    const many = frame.dancers.length > 1;
    for (const d of frame.dancers) {
      if (!d.target) continue;
      const r = typeof d.params.radius === "number" ? d.params.radius : 0.5;
      cross(toScreen(d.target[0], d.target[1]), many ? colourOf(d.name) : COLOUR.target, r);
    }
    if (state.pending) {
      // The finger's point at once, before the engine answers.
      const p = toScreen(state.pending.x, state.pending.z);
      ctx.setLineDash([6, 5]); circle(p, 22, COLOUR.pending, 2); ctx.setLineDash([]);
      cross(p, COLOUR.pending, 0);
    }

    const about = addressed(frame);
    const perf = frame.performer;
    if (perf) {
      const at = toScreen(perf.pos[0], perf.pos[1]);
      const clear = about.params.min_distance;
      if (typeof clear === "number") circle(at, clear * view.scale, perf.stale ? COLOUR.stale : "#46708c", 1.5);
      if (about.mode === "partner") {
        ctx.setLineDash([8, 8]);
        for (const k of ["near", "far"]) if (typeof about.params[k] === "number") circle(at, about.params[k] * view.scale, COLOUR.band, 1.5);
        ctx.setLineDash([]);
      }
      const colour = perf.stale ? COLOUR.stale : COLOUR.performer;
      if (perf.joints && setup.performer_bones) skeleton(perf.joints, setup.performer_bones, colour, 3);
      else circle(at, 9, colour, 0, true);
      if (Math.hypot(perf.vel[0], perf.vel[1]) > 0.05) heading(perf.pos[0], perf.pos[1], Math.atan2(perf.vel[0], perf.vel[1]), colour);
    }

    frame.dancers.forEach((d, i) => {
      const colour = colourOf(d.name);
      const before = prev && prev.dancers[i] && prev.dancers[i].name === d.name ? prev.dancers[i] : null;
      let joints = d.joints, root = d.root;
      if (before && before.joints.length === d.joints.length && alpha < 1) {
        joints = d.joints.map((v, k) => before.joints[k] + (v - before.joints[k]) * alpha);
        root = [0, 1].map((k) => before.root[k] + (d.root[k] - before.root[k]) * alpha);
      }
      skeleton(joints, setup.bones, colour, 3);
      heading(root[0], root[1], d.heading, colour);
      const at = toScreen(root[0], root[1]);
      if (many) label(d.name, [at[0] + 14, at[1] + 14], colour, "left", 14);
      if (many && d.name === state.selected) circle(at, 0.55 * view.scale, COLOUR.text, 2);
    });

    const c = frame.clock;
    if (c && c.beats > 0) {
      // A ring that flares on each beat and fades until the next, as on the stage view.
      const beat = frame.paused ? c.beat : c.beat + ((now - state.arrived) / 1000) * (c.bpm / 60);
      const fade = Math.pow(1 - (beat % 1), 2);
      if (fade > 0.05) {
        const down = Math.floor(beat) % c.beats === 0;
        const k = (0.4 + 0.6 * fade) * (down ? 1 : 0.6);
        const d0 = frame.dancers[0];
        circle(toScreen(d0.root[0], d0.root[1]), 0.45 * view.scale * (1 + 0.6 * fade),
          `rgb(${PULSE.map((v) => Math.round(v * k)).join(",")})`, 3);
      }
    }
    drawStatus();
  }

  // -- the words ------------------------------------------------------------------------------
  function drawStatus() {
    const frame = state.frame, setup = state.setup;
    const parts = [];
    const warn = [];
    if (!state.connected) warn.push("connection to the show lost: reconnecting");
    if (frame && setup) {
      const about = addressed(frame);
      const who = frame.dancers.length > 1 ? (state.selected ? state.selected : "all") + ": " : "";
      parts.push(who + about.mode);
      parts.push(frame.paused ? "PAUSED" : `${frame.rate.toFixed(0)}/${Math.round(setup.tick_rate)} Hz`);
      parts.push(`t ${frame.time.toFixed(1)} s`);
      if (frame.clock) parts.push(`${frame.clock.bpm.toFixed(1)} BPM \u00b7 beat ${Math.floor(frame.clock.beat) + 1}/${frame.clock.beats}`);
      if (frame.gesture) parts.push("gesture " + frame.gesture);
      if (state.connected && performance.now() - state.arrived > 2000) warn.push(`no frame from the engine for ${((performance.now() - state.arrived) / 1000).toFixed(0)} s`);
      warn.push(...frame.warnings);
    }
    const status = parts.join("  \u00b7  ") || (state.connected ? "connected" : "connecting");
    if ($("status").textContent !== status) $("status").textContent = status;
    const list = $("warnings");
    const text = warn.join("\n");
    if (list.dataset.text !== text) {
      list.dataset.text = text;
      list.replaceChildren(...warn.map((w) => { const li = document.createElement("li"); li.textContent = w; return li; }));
    }
  }

  let toastTimer = 0;
  function toast(text, refused) {
    const t = $("toast");
    t.textContent = text;
    t.classList.toggle("refused", !!refused);
    t.hidden = false;
    clearTimeout(toastTimer);
    toastTimer = setTimeout(() => { t.hidden = true; }, 4000);
  }

  // -- the stage under the finger -------------------------------------------------------------
  // One finger sets the target where it lifts (drawn at once); a second finger down at any
  // time cancels it, so two fingers never do what one does.
  const down = new Set();
  let gesture = null;

  function preview(e) {
    const r = canvas.getBoundingClientRect();
    const [x, z] = toStage(e.clientX - r.left, e.clientY - r.top);
    state.pending = { x, z, at: performance.now(), sent: false };
  }

  canvas.addEventListener("pointerdown", (e) => {
    e.preventDefault();
    if (!state.setup) return;
    canvas.setPointerCapture(e.pointerId);
    down.add(e.pointerId);
    if (down.size === 1) { gesture = { id: e.pointerId, multi: false }; preview(e); }
    else if (gesture) { gesture.multi = true; state.pending = null; }
  });
  canvas.addEventListener("pointermove", (e) => {
    if (gesture && !gesture.multi && e.pointerId === gesture.id && down.has(e.pointerId)) preview(e);
  });
  function lift(e, commit) {
    if (!down.has(e.pointerId)) return;
    down.delete(e.pointerId);
    if (gesture && e.pointerId === gesture.id && !gesture.multi && commit && state.pending) {
      state.pending.sent = true;
      send({ cmd: "target", target: [state.pending.x, state.pending.z], dancer: state.selected });
    }
    if (!commit) state.pending = null;
    if (down.size === 0) gesture = null;
  }
  canvas.addEventListener("pointerup", (e) => lift(e, true));
  canvas.addEventListener("pointercancel", (e) => lift(e, false));
  canvas.addEventListener("contextmenu", (e) => e.preventDefault());

  function settlePending(frame) {
    const p = state.pending;
    if (!p || !p.sent) return;
    const d = addressed(frame);
    const there = d.target && Math.hypot(d.target[0] - p.x, d.target[1] - p.z) < 0.02;
    if (there || performance.now() - p.at > 3000) state.pending = null;
  }

  // -- the controls ---------------------------------------------------------------------------
  function button(text, onpress) {
    const b = document.createElement("button");
    b.type = "button";
    b.textContent = text;
    b.addEventListener("click", onpress);
    return b;
  }

  // Instant feedback on every press, before the engine answers.
  document.addEventListener("pointerdown", (e) => {
    const b = e.target.closest && e.target.closest("button");
    if (!b) return;
    b.classList.add("flash");
    setTimeout(() => b.classList.remove("flash"), 150);
  });

  function buildControls() {
    const setup = state.setup;
    const dancers = $("dancers");
    dancers.hidden = setup.dancers.length < 2;
    dancers.replaceChildren();
    if (setup.dancers.length > 1) {
      const pick = (name) => { state.selected = name; updateControls(true); };
      const all = button("All", () => pick(null));
      all.dataset.dancer = "";
      dancers.append(all);
      for (const d of setup.dancers) {
        const b = button(d.name, () => pick(d.name));
        b.dataset.dancer = d.name;
        b.style.borderLeft = "6px solid " + d.colour;
        dancers.append(b);
      }
    }
    const modes = $("modes");
    modes.replaceChildren(...setup.modes.map((m) => {
      const b = button(m.name, () => {
        send({ cmd: "mode", name: m.name, params: state.chosen[m.name] || {}, dancer: state.selected });
      });
      b.dataset.mode = m.name;
      if (m.doc) b.title = m.doc;
      return b;
    }));
    shownParams = null;
    updateControls(true);
  }

  let shownParams = null; // the mode whose sliders are shown
  let dragging = null; // the slider under a finger: frames do not move it meanwhile
  let lastSlide = 0;

  function updateControls(force) {
    const setup = state.setup, frame = state.frame;
    if (!setup) return;
    for (const b of $("dancers").children) b.setAttribute("aria-pressed", String((b.dataset.dancer || null) === state.selected));
    if (!frame) return;
    const about = addressed(frame);
    for (const b of $("modes").children) b.setAttribute("aria-pressed", String(b.dataset.mode === about.mode));
    const pause = $("pause");
    const label = frame.paused ? "Resume" : "Pause";
    if (pause.textContent !== label) pause.textContent = label;
    pause.setAttribute("aria-pressed", String(frame.paused));
    const g = $("gestures");
    g.setAttribute("aria-pressed", String(frame.gestures_on));
    g.disabled = !frame.gestures_read; // nothing to turn on: no recordings, or no skeleton
    const gl = frame.gestures_read ? (frame.gestures_on ? "Gestures on" : "Gestures off") : "No gestures";
    if (g.textContent !== gl) g.textContent = gl;
    timeline(frame);
    const key = about.mode + "|" + (state.selected || "");
    if (force || shownParams !== key) { shownParams = key; buildParams(about); }
    for (const row of $("params").querySelectorAll(".param")) {
      const input = row.querySelector("input");
      const v = about.params[input.name];
      if (input !== dragging && typeof v === "number" && Number(input.value) !== v) {
        input.value = String(v);
        row.querySelector(".value").textContent = show(v, row.dataset.unit, input.step);
      }
    }
  }

  // A replay's timeline (duet replay LOG --web): where it is, how fast, seek and step.
  let seeking = false;
  function clock(seconds) {
    const s = Math.floor(seconds), m = Math.floor(s / 60);
    return m + ":" + String(s % 60).padStart(2, "0");
  }
  function timeline(frame) {
    const p = frame.playback, box = $("timeline");
    box.hidden = !p;
    if (!p) return;
    const rate = state.setup.tick_rate;
    const seek = $("seek");
    seek.max = String(p.ticks);
    if (!seeking) seek.value = String(p.tick);
    $("when").textContent = (p.what_if ? "what if " : "replay ") + clock(p.tick / rate) + " / " + clock(p.ticks / rate);
    $("speed").textContent = p.paused ? "paused" : "x" + p.speed;
  }
  function seekBy(seconds) {
    const f = state.frame;
    if (f && f.playback) send({ cmd: "seek", seconds: Math.max(0, f.playback.tick / state.setup.tick_rate + seconds) });
  }
  $("seek").addEventListener("pointerdown", () => { seeking = true; });
  $("seek").addEventListener("change", () => {
    seeking = false;
    send({ cmd: "seek", seconds: Number($("seek").value) / state.setup.tick_rate });
  });
  $("back").addEventListener("click", () => seekBy(-5));
  $("on").addEventListener("click", () => seekBy(5));
  $("stepback").addEventListener("click", () => send({ cmd: "step", ticks: -1 }));
  $("step").addEventListener("click", () => send({ cmd: "step", ticks: 1 }));
  const speedBy = (k) => {
    const f = state.frame;
    const [lo, hi] = state.setup.speeds; // the replay's bounds, from the engine's side
    if (f && f.playback) send({ cmd: "speed", factor: Math.min(hi, Math.max(lo, f.playback.speed * k)) });
  };
  $("slower").addEventListener("click", () => speedBy(0.5));
  $("faster").addEventListener("click", () => speedBy(2));

  function show(v, unit, step) {
    const digits = Number(step) >= 1 ? 0 : Number(step) >= 0.1 ? 1 : 2;
    return Number(v).toFixed(digits) + (UNITS[unit] ? " " + UNITS[unit] : "");
  }

  function buildParams(about) {
    const box = $("params");
    box.replaceChildren();
    const spec = state.setup.modes.find((m) => m.name === about.mode);
    if (!spec || !spec.params.length) return;
    const h = document.createElement("h2");
    h.textContent = about.mode + (state.frame.dancers.length > 1 ? " \u00b7 " + (state.selected || "all") : "");
    box.append(h);
    for (const p of spec.params) {
      const row = document.createElement("label");
      row.className = "param";
      row.dataset.unit = p.unit;
      const name = document.createElement("span");
      name.textContent = p.name.replace(/_/g, " ");
      const value = document.createElement("span");
      value.className = "value";
      const input = document.createElement("input");
      input.type = "range";
      input.name = p.name;
      input.min = String(p.min);
      input.max = String(p.max);
      const span = p.max - p.min;
      input.step = p.integer ? "1" : String(span > 20 ? 0.5 : span > 2 ? 0.05 : 0.01);
      const v = typeof about.params[p.name] === "number" ? about.params[p.name] : p.default;
      input.value = String(v);
      value.textContent = show(v, p.unit, input.step);
      const doc = document.createElement("span");
      doc.className = "doc";
      doc.textContent = p.doc + " (default " + show(p.default, p.unit, input.step) + ")";
      const apply = () => {
        const f = state.frame;
        if (!f) return;
        const now = addressed(f);
        const params = { ...now.params, [p.name]: Number(input.value) };
        for (const k of Object.keys(params)) if (typeof params[k] !== "number") delete params[k];
        state.chosen[now.mode] = params;
        send({ cmd: "mode", name: now.mode, params, dancer: state.selected });
      };
      input.addEventListener("pointerdown", () => { dragging = input; });
      input.addEventListener("input", () => {
        value.textContent = show(input.value, p.unit, input.step);
        const t = performance.now();
        if (t - lastSlide > 250) { lastSlide = t; apply(); } // live while dragging, 4 a second
      });
      input.addEventListener("change", () => { dragging = null; apply(); });
      row.append(name, value, input, doc);
      box.append(row);
    }
  }

  $("pause").addEventListener("click", () => send({ cmd: state.frame && state.frame.paused ? "resume" : "pause" }));
  $("clear").addEventListener("click", () => { state.pending = null; send({ cmd: "target", target: null, dancer: state.selected }); });
  // The beat's buttons act on the press, not the release: a tap's time is the beat.
  $("tap").addEventListener("pointerdown", () => send({ cmd: "tap" }));
  $("cue").addEventListener("pointerdown", () => send({ cmd: "cue" }));
  $("gestures").addEventListener("click", () => send({ cmd: "gestures", on: !(state.frame && state.frame.gestures_on) }));
  window.addEventListener("resize", layout);

  connect();
  requestAnimationFrame(draw);
})();
