// The page's wiring: the WebSocket to the monitor server, the controls, the draw loop.
"use strict";

(function () {
  const RECONNECT_MIN_MS = 250;
  const RECONNECT_MAX_MS = 5000;
  const IDLE_REDRAW_MS = 250;
  const DRAG_MIN_PX = 8; // a press that moves less than this is a click: keep the heading

  const $ = (id) => document.getElementById(id);
  const view = new window.Robotd.MapView($("map"));
  const panel = new window.Robotd.Panel($("robot-list"), $("events"));
  const pending = new Map(); // request id -> command name
  const links = new Map(); // link id -> latest summary
  let ws = null;
  let nextId = 1;
  let selected = null;
  let picking = null; // "goto" or "set_pose" while the next click on the map is for it
  let backoff = RECONNECT_MIN_MS;

  function setConn(state, text) {
    const b = $("conn");
    b.className = `badge ${state}`;
    b.textContent = text;
  }

  function showResult(ok, text) {
    const r = $("cmd-result");
    r.className = ok ? "ok" : "error";
    r.textContent = text;
  }

  function ensureRobot(id, index) {
    if (!view.robots.has(id)) {
      view.robots.set(id, { id, name: null, pose: null, state: "waiting", color: view.colorFor(index), trail: [] });
    }
    return view.robots.get(id);
  }

  function select(id) {
    selected = id;
    panel.select(id);
    const l = links.get(id);
    $("sel-name").textContent = l ? `→ ${l.name || l.pub}` : "(pick a robot)";
    $("sel-name").className = l ? "" : "muted";
    for (const b of ["btn-start", "btn-stop", "btn-rate", "btn-goto", "btn-place", "btn-heading"]) $(b).disabled = !l;
  }
  panel.onSelect = select;

  function onLink(summary, events) {
    links.set(summary.id, summary);
    const r = ensureRobot(summary.id, [...links.keys()].indexOf(summary.id));
    r.name = summary.name;
    r.state = summary.state;
    view.dirty = true;
    panel.updateLink(summary, r.color);
    for (const e of events || []) panel.log(e.level, e.text, e.t);
    if (selected === null) select(summary.id);
    else if (selected === summary.id) select(selected);
  }

  function onPoses(poses, truths) {
    const now = performance.now();
    for (const [id, t] of Object.entries(truths || {})) {
      const r = view.robots.get(id);
      if (r) r.truth = t; // drawn as a ghost under the estimate
    }
    for (const [id, p] of Object.entries(poses)) {
      const r = view.robots.get(id);
      if (!r) continue;
      view.pushPose(id, p, now);
      view.dirty = true;
      panel.updatePose(id, p, r.color);
    }
  }

  function onReply(msg) {
    const name = pending.get(msg.id) || (msg.cmd && msg.cmd.cmd) || "command";
    pending.delete(msg.id);
    if (msg.ok) {
      showResult(true, `${name}: ok`);
      if (name === "goto" && msg.cmd) {
        const r = view.robots.get(msg.link);
        view.goal = { x: msg.cmd.x, y: msg.cmd.y, theta: msg.cmd.theta ?? null, color: r ? r.color : "#fff" };
      }
      if (name === "stop") view.goal = null;
      view.dirty = true;
    } else {
      const reason = String(msg.error).startsWith(`${name}: `) ? msg.error.slice(name.length + 2) : msg.error;
      showResult(false, `${name} failed: ${reason}`);
      if (msg.id === null) panel.log("error", `monitor refused a request: ${msg.error}`);
    }
  }

  function onMessage(ev) {
    let msg;
    try {
      msg = JSON.parse(ev.data);
    } catch (err) {
      panel.log("error", `unreadable message from the monitor server: ${err}`);
      return;
    }
    if (msg.type === "hello") {
      view.trailS = msg.trail_s;
      view.setMap(msg.map);
      view.dirty = true;
      $("map-name").textContent = `${msg.map.kind}: ${msg.map.name}`;
      $("cells-toggle").hidden = !msg.map.grid; // the marker room has no CNN cells
      msg.links.forEach((l, i) => ensureRobot(l.id, i));
      for (const l of msg.links) onLink(l, []);
      for (const e of msg.events) panel.log(e.level, e.text, e.t);
      onPoses(msg.poses, msg.truths);
    } else if (msg.type === "poses") onPoses(msg.poses, msg.truths);
    else if (msg.type === "link") onLink(msg.link, msg.events);
    else if (msg.type === "reply") onReply(msg);
    else panel.log("error", `unknown message type ${msg.type} from the monitor server`);
  }

  function connect() {
    const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`;
    ws = new WebSocket(url);
    ws.onopen = () => {
      backoff = RECONNECT_MIN_MS;
      setConn("online", "connected");
    };
    ws.onmessage = onMessage;
    ws.onclose = () => {
      for (const [id, name] of pending) {
        pending.delete(id);
        showResult(false, `${name} failed: connection to the monitor server lost`);
      }
      setConn("offline", `monitor server lost, retrying in ${(backoff / 1000).toFixed(1)} s`);
      setTimeout(connect, backoff);
      backoff = Math.min(backoff * 2, RECONNECT_MAX_MS);
    };
  }

  function send(cmd) {
    if (selected === null) {
      showResult(false, "pick a robot first");
      return;
    }
    if (!ws || ws.readyState !== WebSocket.OPEN) {
      showResult(false, `${cmd.cmd} not sent: no connection to the monitor server`);
      return;
    }
    const id = nextId++;
    pending.set(id, cmd.cmd);
    ws.send(JSON.stringify({ type: "command", id, link: selected, cmd: { v: 1, ...cmd } }));
    showResult(true, `${cmd.cmd}: sent…`);
    $("cmd-result").className = "muted";
  }

  $("btn-start").onclick = () => send({ cmd: "start" });
  $("btn-stop").onclick = () => send({ cmd: "stop" });
  $("btn-heading").onclick = () => send({ cmd: "set_heading_offset" });
  $("btn-rate").onclick = () => {
    const interval = Number($("interval").value);
    if (!(interval > 0) || !isFinite(interval)) {
      showResult(false, `interval must be a positive number of seconds, got "${$("interval").value}"`);
      return;
    }
    send({ cmd: "set_rate", hz: 1 / interval });
  };

  const PICK_HINTS = {
    goto: "click the goal on the map (drag to set the heading; Esc cancels)",
    set_pose: "click where the robot stands (drag to set its heading; Esc cancels)",
  };
  function armPick(mode) {
    picking = mode;
    $("btn-goto").classList.toggle("armed", mode === "goto");
    $("btn-place").classList.toggle("armed", mode === "set_pose");
    $("map-hint").hidden = mode === null;
    $("map-hint").textContent = mode ? PICK_HINTS[mode] : "";
    if (mode === null) view.drag = null;
    view.dirty = true;
  }
  $("btn-goto").onclick = () => armPick(picking === "goto" ? null : "goto");
  $("btn-place").onclick = () => armPick(picking === "set_pose" ? null : "set_pose");
  document.addEventListener("keydown", (e) => {
    if (e.key === "Escape") armPick(null);
  });
  $("show-cells").onchange = (e) => {
    view.showCells = e.target.checked;
    view.dirty = true;
  };
  $("show-trail").onchange = (e) => {
    view.showTrail = e.target.checked;
    view.dirty = true;
  };

  const canvas = $("map");
  let press = null;
  function canvasXY(e) {
    const rect = canvas.getBoundingClientRect();
    return [e.clientX - rect.left, e.clientY - rect.top];
  }
  canvas.addEventListener("mousedown", (e) => {
    if (picking === null) return;
    const [px, py] = canvasXY(e);
    const [x, y] = view.toWorld(px, py);
    const r = selected !== null ? view.robots.get(selected) : null;
    press = { px, py };
    // theta null until the press is dragged: the contract's "any heading"
    view.drag = { x, y, theta: null, color: r ? r.color : "#fff" };
    view.dirty = true;
  });
  canvas.addEventListener("mousemove", (e) => {
    const [px, py] = canvasXY(e);
    const [x, y] = view.toWorld(px, py);
    $("cursor").textContent = `x ${x.toFixed(2)} m  y ${y.toFixed(2)} m`;
    if (press && view.drag && Math.hypot(px - press.px, py - press.py) >= DRAG_MIN_PX) {
      view.drag.theta = Math.atan2(-(py - press.py), px - press.px);
      view.dirty = true;
    }
  });
  canvas.addEventListener("mouseup", () => {
    if (!press || !view.drag) return;
    const g = view.drag;
    const mode = picking;
    press = null;
    armPick(null);
    const cmd = { cmd: mode, x: g.x, y: g.y };
    if (g.theta !== null) cmd.theta = g.theta;
    else if (mode === "set_pose") {
      // set_pose needs a heading: without a drag, keep the one the robot believes
      const r = view.robots.get(selected);
      cmd.theta = r && r.pose ? r.pose.theta : Math.PI / 2;
    }
    send(cmd);
  });

  window.addEventListener("resize", () => {
    view.resize();
    view.dirty = true;
  });
  // Redraw when something changed, and a few times a second for the fading trails: an
  // operator's laptop should not spend a core repainting a still map at 60 fps.
  let lastDraw = 0;
  function frame(now) {
    if (view.dirty || now - lastDraw > IDLE_REDRAW_MS) {
      view.draw(now);
      view.dirty = false;
      lastDraw = now;
    }
    requestAnimationFrame(frame);
  }
  select(null);
  connect();
  requestAnimationFrame(frame);

  // For tests and for the curious at the console: read-only views of the page's state.
  window.monitor = {
    view,
    links,
    selected: () => selected,
    pending: () => pending.size,
    connected: () => ws !== null && ws.readyState === WebSocket.OPEN,
  };
})();
