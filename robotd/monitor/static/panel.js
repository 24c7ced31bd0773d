// The side panel: one card per robot (label, pose, CNN cell, health, command status) and
// the operator's message log. Text only through textContent: nothing from the network is
// ever parsed as HTML.
"use strict";

(function () {
  const MAX_LOG = 200;
  const MAX_STATUS_CHARS = 110; // the whole text is in the tooltip
  const MAX_FIGURES_CHARS = 90;

  function clip(text, n) {
    return text.length > n ? `${text.slice(0, n - 1)}…` : text;
  }

  function el(tag, attrs, ...children) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k === "class") e.className = v;
      else if (k === "style") Object.assign(e.style, v);
      else e.setAttribute(k, v);
    }
    for (const ch of children) e.append(ch);
    return e;
  }

  function fmt(v, digits) {
    return typeof v === "number" && isFinite(v) ? v.toFixed(digits) : "–";
  }

  function deg(rad, digits) {
    return typeof rad === "number" ? fmt((rad * 180) / Math.PI, digits) : "–";
  }

  function num(v) {
    return Number.isInteger(v) ? `${v}` : v.toFixed(v >= 100 ? 0 : 1);
  }

  // One line of figures for a component (messages.schema.json, $defs/component): why it
  // is not ok, its rates, the p99 of its latencies, its non-zero fault counters, restarts.
  // Unknown keys the daemon may add later are shown too, when they are plain values.
  function figures(c) {
    const out = [];
    if (typeof c.reason === "string" && c.reason) out.push(c.reason);
    for (const [k, v] of Object.entries(c.rates_hz || {})) if (typeof v === "number") out.push(`${k} ${num(v)} Hz`);
    for (const [k, v] of Object.entries(c.latency_ms || {})) {
      if (v && typeof v.p99 === "number") out.push(`${k} p99 ${num(v.p99)} ms`);
    }
    for (const [k, v] of Object.entries(c.faults || {})) if (v) out.push(`${k} ×${v}`);
    if (c.restarts) out.push(`restarts ${c.restarts}`);
    for (const [k, v] of Object.entries(c)) {
      if (["state", "reason", "rates_hz", "latency_ms", "faults", "restarts", "name"].includes(k)) continue;
      if (typeof v === "number") out.push(`${k} ${num(v)}`);
      else if (typeof v === "string" && v) out.push(`${k}: ${v}`);
    }
    return out.join(", ");
  }

  function healthRows(health) {
    if (!health) return [];
    let comps = health.components;
    if (Array.isArray(comps)) comps = Object.fromEntries(comps.map((c, i) => [c.name || `#${i}`, c]));
    if (!comps || typeof comps !== "object") return [];
    return Object.entries(comps).map(([name, c]) => {
      if (typeof c === "string") return { name, state: c, figures: "" };
      return { name, state: String(c.state ?? "?"), figures: figures(c) };
    });
  }

  function motionText(health) {
    const m = health && health.motion;
    if (!m) return { text: "", cls: "" };
    const rate = typeof m.pose_rate_hz === "number" ? ` · pose every ${fmt(1 / m.pose_rate_hz, 3)} s (${num(m.pose_rate_hz)} Hz)` : "";
    if (!m.enabled) return { text: `motion off${m.stop_reason ? ": " + m.stop_reason : ""}${rate}`, cls: "muted" };
    // started, but the safety gate may still hold the motors: the operator must see why
    if (m.stop_reason) return { text: `motion on · ${m.mode} · held: ${m.stop_reason}${rate}`, cls: "warn" };
    return { text: `motion on · ${m.mode}${rate}`, cls: "" };
  }

  function statusText(link) {
    if (link.status_error) return { text: `commands: ${link.status_error}`, cls: "error" };
    if (!link.status) return { text: "commands: asking…", cls: "muted" };
    return { text: "commands: reachable", cls: "muted" };
  }

  class Panel {
    constructor(listEl, eventsEl) {
      this.listEl = listEl;
      this.eventsEl = eventsEl;
      this.cards = new Map();
      this.onSelect = () => {};
    }

    card(id, color) {
      let card = this.cards.get(id);
      if (card) return card;
      if (this.cards.size === 0) this.listEl.replaceChildren();
      const parts = {
        root: el("div", { class: "robot", "data-link": id }),
        name: el("b", { class: "name" }),
        state: el("span", { class: "badge state" }),
        pose: el("div", { class: "pose" }),
        motion: el("div", { class: "mono motion" }),
        sigma: el("div", { class: "mono sigma" }),
        cell: el("div", { class: "mono cell" }),
        summary: el("div", { class: "summary" }),
        motion2: el("div", { class: "motion-state" }),
        status: el("div", { class: "status" }),
        health: el("table", { class: "health" }),
        endpoint: el("div", { class: "endpoint" }),
      };
      const title = el(
        "div",
        { class: "title" },
        el("span", { class: "swatch", style: { background: color } }),
        parts.name,
        parts.state,
      );
      parts.root.append(title, parts.pose, parts.motion, parts.sigma, parts.cell, parts.summary,
        parts.motion2, parts.health, parts.status, parts.endpoint);
      parts.root.addEventListener("click", () => this.onSelect(id));
      this.listEl.append(parts.root);
      this.cards.set(id, parts);
      return parts;
    }

    select(id) {
      for (const [k, c] of this.cards) c.root.classList.toggle("selected", k === id);
    }

    updateLink(link, color) {
      const c = this.card(link.id, color);
      c.name.textContent = link.name || link.pub;
      c.state.textContent = link.state + (link.age_s !== null && link.state !== "online" ? ` (${link.age_s.toFixed(1)} s)` : "");
      c.state.className = `badge state ${link.state}`;
      const st = statusText(link);
      c.status.textContent = st.text;
      c.status.className = `status ${st.cls}`;
      c.endpoint.textContent = `pose ${link.pub} · commands ${link.cmd}`;
      const h = link.health;
      // the status line already starts with the overall state (systemd's STATUS= line)
      const status = h ? String(h.status || h.state) : "no health report yet";
      c.summary.textContent = clip(status, MAX_STATUS_CHARS);
      c.summary.title = status;
      c.summary.className = `summary ${h && h.state !== "ok" ? "warn" : "muted"}`;
      const mt = motionText(h);
      c.motion2.textContent = mt.text;
      c.motion2.className = `motion-state ${mt.cls}`;
      const rows = healthRows(link.health);
      c.health.replaceChildren(
        ...rows.map((r) =>
          el("tr", {}, el("td", {}, r.name), el("td", {}, el("span", { class: `badge ${r.state}` }, r.state)),
            el("td", { class: "muted", title: r.figures }, clip(r.figures, MAX_FIGURES_CHARS))),
        ),
      );
    }

    updatePose(id, p, color) {
      const c = this.card(id, color);
      c.pose.textContent = `x ${fmt(p.x, 2)} m  y ${fmt(p.y, 2)} m  θ ${deg(p.theta, 1)}°`;
      const speed = Math.hypot(p.vx, p.vy);
      c.motion.textContent = `v ${fmt(speed, 2)} m/s  ω ${deg(p.omega, 0)}°/s  via ${p.source}`;
      c.sigma.textContent = `σx ${fmt(Math.sqrt(p.cov[0]), 3)} m  σy ${fmt(Math.sqrt(p.cov[4]), 3)} m  σθ ${deg(Math.sqrt(p.cov[8]), 1)}°`;
      c.cell.textContent =
        p.cell === null || p.cell === undefined
          ? "CNN: no cell yet"
          : `CNN cell ${p.cell}  confidence ${fmt(p.cell_p, 2)}`;
    }

    log(level, text, t) {
      const when = new Date((t || Date.now() / 1000) * 1000).toLocaleTimeString();
      const li = el("li", { class: level }, el("time", {}, when), text);
      this.eventsEl.prepend(li);
      while (this.eventsEl.children.length > MAX_LOG) this.eventsEl.lastChild.remove();
    }
  }

  window.Robotd = Object.assign(window.Robotd || {}, { Panel, healthRows, motionText });
})();
