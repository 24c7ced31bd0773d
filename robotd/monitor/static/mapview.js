// The map canvas: the field or room to scale (frame F, metres, x right, y up), a metre
// grid, the CNN cells, and each robot with heading, covariance ellipse, trail and label.
"use strict";

(function () {
  const CHI2_95_2DOF = 5.991; // 95 % ellipse of a 2-D Gaussian
  const ROBOT_RADIUS_M = 0.22; // drawn size of a robot (the paper's robot is ~45 cm wide)
  const MARGIN_PX = 28;
  const PALETTE = ["#ff7b00", "#00c2ff", "#ff3df2", "#ffe600", "#7cff4f", "#b18cff"];

  class MapView {
    constructor(canvas) {
      this.canvas = canvas;
      this.ctx = canvas.getContext("2d");
      this.map = null;
      this.robots = new Map(); // link id -> {pose, name, state, color, trail: [{x, y, t}]}
      this.goal = null; // {x, y, theta, color}
      this.drag = null; // goal being placed: {x, y, theta}
      this.showCells = true;
      this.showTrail = true;
      this.trailS = 15;
      this.dirty = true; // monitor.js redraws when set
      this.scale = 1;
      this.ox = 0;
      this.oy = 0;
    }

    colorFor(index) {
      return PALETTE[index % PALETTE.length];
    }

    setMap(map) {
      this.map = map;
      this.resize();
    }

    resize() {
      const dpr = window.devicePixelRatio || 1;
      const w = this.canvas.clientWidth;
      const h = this.canvas.clientHeight;
      this.canvas.width = Math.round(w * dpr);
      this.canvas.height = Math.round(h * dpr);
      this.ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
      if (!this.map) return;
      const [x0, y0, x1, y1] = this.map.bounds;
      this.scale = Math.min((w - 2 * MARGIN_PX) / (x1 - x0), (h - 2 * MARGIN_PX) / (y1 - y0));
      this.ox = (w - this.scale * (x1 - x0)) / 2 - this.scale * x0;
      this.oy = (h + this.scale * (y1 - y0)) / 2 + this.scale * y0;
    }

    // Frame F (m) -> CSS pixels of the canvas, and back.
    toScreen(x, y) {
      return [this.ox + x * this.scale, this.oy - y * this.scale];
    }

    toWorld(px, py) {
      return [(px - this.ox) / this.scale, (this.oy - py) / this.scale];
    }

    pushPose(id, pose, now) {
      const r = this.robots.get(id);
      if (!r) return;
      if (r.pose && pose.seq < r.pose.seq) r.trail = []; // the robot restarted
      r.pose = pose;
      r.trail.push({ x: pose.x, y: pose.y, t: now });
      const cutoff = now - this.trailS * 1000;
      while (r.trail.length && r.trail[0].t < cutoff) r.trail.shift();
    }

    draw(now) {
      const c = this.ctx;
      c.clearRect(0, 0, this.canvas.clientWidth, this.canvas.clientHeight);
      if (!this.map) return;
      this.drawGround(c);
      this.drawMetreGrid(c);
      if (this.showCells && this.map.grid) this.drawCells(c);
      this.drawMarkings(c);
      for (const r of this.robots.values()) if (r.truth) this.drawTruth(c, r);
      for (const r of this.robots.values()) if (r.pose) this.drawRobot(c, r, now);
      const g = this.drag || this.goal;
      if (g) this.drawGoal(c, g);
    }

    drawGround(c) {
      const m = this.map;
      const [x0, y0, x1, y1] = m.carpet;
      const [a, b] = this.toScreen(x0, y1);
      c.fillStyle = m.kind === "field" ? "#1d6b34" : "#2b3036";
      c.fillRect(a, b, (x1 - x0) * this.scale, (y1 - y0) * this.scale);
    }

    drawMetreGrid(c) {
      const [x0, y0, x1, y1] = this.map.bounds;
      const step = this.scale < 18 ? 2 : 1; // keep labels apart on small screens
      c.lineWidth = 1;
      c.font = "11px sans-serif";
      c.fillStyle = "rgba(230,233,236,0.75)";
      for (let x = Math.ceil(x0); x <= x1 + 1e-9; x += 1) {
        const [sx] = this.toScreen(x, 0);
        c.strokeStyle = x % 5 === 0 ? "rgba(255,255,255,0.32)" : "rgba(255,255,255,0.14)";
        this.line(c, sx, this.toScreen(0, y0)[1], sx, this.toScreen(0, y1)[1]);
        if (x % step === 0) c.fillText(`${x}`, sx - 3, this.toScreen(0, y0)[1] + 13);
      }
      for (let y = Math.ceil(y0); y <= y1 + 1e-9; y += 1) {
        const [, sy] = this.toScreen(0, y);
        c.strokeStyle = y % 5 === 0 ? "rgba(255,255,255,0.32)" : "rgba(255,255,255,0.14)";
        this.line(c, this.toScreen(x0, 0)[0], sy, this.toScreen(x1, 0)[0], sy);
        if (y % step === 0) c.fillText(`${y}`, this.toScreen(x0, 0)[0] - 18, sy + 4);
      }
      c.fillText("x (m) →", this.toScreen(x1, 0)[0] - 44, this.toScreen(0, y0)[1] + 25);
      c.fillText("y (m) ↑", this.toScreen(x0, 0)[0] - 24, this.toScreen(0, y1)[1] - 10);
    }

    drawCells(c) {
      const g = this.map.grid;
      c.save();
      c.setLineDash([3, 4]);
      c.strokeStyle = "rgba(255,255,160,0.22)";
      for (let i = 0; i <= g.cols; i++) {
        const [sx, sy0] = this.toScreen(i * g.cell_m, 0);
        this.line(c, sx, sy0, sx, this.toScreen(0, g.rows * g.cell_m)[1]);
      }
      for (let j = 0; j <= g.rows; j++) {
        const [sx0, sy] = this.toScreen(0, j * g.cell_m);
        this.line(c, sx0, sy, this.toScreen(g.cols * g.cell_m, 0)[0], sy);
      }
      c.restore();
      for (const r of this.robots.values()) {
        const p = r.pose;
        if (!p || p.cell === null || p.cell === undefined) continue;
        const col = p.cell % g.cols;
        const row = Math.floor(p.cell / g.cols);
        const [sx, sy] = this.toScreen(col * g.cell_m, (row + 1) * g.cell_m);
        const alpha = 0.15 + 0.45 * Math.max(0, Math.min(1, p.cell_p ?? 0));
        c.fillStyle = hexAlpha(r.color, alpha);
        c.fillRect(sx, sy, g.cell_m * this.scale, g.cell_m * this.scale);
      }
    }

    drawMarkings(c) {
      const m = this.map;
      c.strokeStyle = "#f4f4f4";
      c.lineWidth = Math.max(1, m.line_width_m * this.scale);
      for (const [x0, y0, x1, y1] of m.segments) {
        const [a, b] = this.toScreen(x0, y0);
        const [d, e] = this.toScreen(x1, y1);
        this.line(c, a, b, d, e);
      }
      for (const [cx, cy, r, a0, a1] of m.arcs) {
        const [sx, sy] = this.toScreen(cx, cy);
        c.beginPath();
        // y is flipped on screen, so a CCW sweep in F is a CW sweep on the canvas.
        c.arc(sx, sy, r * this.scale, -a1, -a0);
        c.stroke();
      }
      c.fillStyle = "#f4f4f4";
      for (const [x, y] of m.points) {
        const [sx, sy] = this.toScreen(x, y);
        c.beginPath();
        c.arc(sx, sy, Math.max(2, 0.06 * this.scale), 0, 2 * Math.PI);
        c.fill();
      }
      this.drawGoals(c);
      for (const mk of m.markers || []) this.drawMarker(c, mk);
    }

    // A wall marker seen from above: a bar along the wall as wide as the marker, a tick
    // the way it faces, and its id and height.
    drawMarker(c, mk) {
      const [sx, sy] = this.toScreen(mk.x, mk.y);
      const n = mk.normal || [0, 1];
      const half = ((mk.size_m || 0.3) / 2) * this.scale;
      const thick = Math.max(4, 0.08 * this.scale);
      const tx = -n[1]; // along the wall, on screen (y flipped)
      const ty = -n[0];
      const nx = n[0];
      const ny = -n[1];
      c.fillStyle = "#000";
      c.strokeStyle = "#fff";
      c.lineWidth = 1.5;
      c.beginPath();
      c.moveTo(sx - tx * half, sy - ty * half);
      c.lineTo(sx + tx * half, sy + ty * half);
      c.lineTo(sx + tx * half + nx * thick, sy + ty * half + ny * thick);
      c.lineTo(sx - tx * half + nx * thick, sy - ty * half + ny * thick);
      c.closePath();
      c.fill();
      c.stroke();
      c.strokeStyle = "#ffd166";
      c.lineWidth = 2;
      this.line(c, sx + nx * thick, sy + ny * thick, sx + nx * (thick + 14), sy + ny * (thick + 14));
      c.fillStyle = "#fff";
      c.font = "12px sans-serif";
      const label = `#${mk.id}  z ${mk.z.toFixed(1)} m`;
      const w = c.measureText(label).width;
      const lx = sx + nx * (thick + 22) - (nx < -0.5 ? w : nx > 0.5 ? 0 : w / 2);
      c.fillText(label, lx, sy + ny * (thick + 22) + 4);
    }

    drawGoals(c) {
      const m = this.map;
      if (!m.goal_width_m) return;
      const [x0, y0, x1, y1] = m.playing_area;
      const cx = (x0 + x1) / 2;
      const w = m.goal_width_m;
      const d = m.goal_depth_m;
      const goals = [[y0 - d, "#3b82f6"], [y1, "#facc15"]]; // own half blue, far half yellow
      for (const [gy, color] of goals) {
        const [sx, sy] = this.toScreen(cx - w / 2, gy + d);
        c.fillStyle = color;
        c.fillRect(sx, sy, w * this.scale, d * this.scale);
      }
    }

    // Where the robot really is (robotd sim's world, or a global camera): a dashed ghost
    // with its heading, under the estimate, so the gap between the two is what one sees.
    drawTruth(c, r) {
      const t = r.truth;
      const [sx, sy] = this.toScreen(t.x, t.y);
      const rr = Math.max(5, ROBOT_RADIUS_M * this.scale);
      c.save();
      c.strokeStyle = "rgba(255,255,255,0.85)";
      c.lineWidth = 1.5;
      c.setLineDash([4, 3]);
      c.beginPath();
      c.arc(sx, sy, rr, 0, 2 * Math.PI);
      c.stroke();
      c.setLineDash([]);
      this.line(c, sx, sy, sx + Math.cos(t.theta) * rr * 1.8, sy - Math.sin(t.theta) * rr * 1.8);
      c.restore();
    }

    drawRobot(c, r, now) {
      const p = r.pose;
      const live = r.state === "online";
      const color = live ? r.color : "#8b949e";
      if (this.showTrail && r.trail.length > 1) {
        c.lineWidth = 2;
        for (let i = 1; i < r.trail.length; i++) {
          const age = (now - r.trail[i].t) / (this.trailS * 1000);
          c.strokeStyle = hexAlpha(color, Math.max(0, 0.85 * (1 - age)));
          const [a, b] = this.toScreen(r.trail[i - 1].x, r.trail[i - 1].y);
          const [d, e] = this.toScreen(r.trail[i].x, r.trail[i].y);
          this.line(c, a, b, d, e);
        }
      }
      const [sx, sy] = this.toScreen(p.x, p.y);
      this.drawEllipse(c, p, sx, sy, color);
      // heading uncertainty: a wedge of +-2 sigma_theta
      const sth = Math.sqrt(Math.max(0, p.cov[8]));
      const rr = ROBOT_RADIUS_M * this.scale;
      if (sth > 0.005) {
        c.fillStyle = hexAlpha(color, 0.18);
        c.beginPath();
        c.moveTo(sx, sy);
        c.arc(sx, sy, rr * 2.6, -p.theta - 2 * Math.min(sth, Math.PI / 2), -p.theta + 2 * Math.min(sth, Math.PI / 2));
        c.closePath();
        c.fill();
      }
      c.fillStyle = hexAlpha(color, live ? 0.9 : 0.5);
      c.strokeStyle = "#000";
      c.lineWidth = 1.5;
      c.setLineDash(live ? [] : [4, 3]);
      c.beginPath();
      c.arc(sx, sy, Math.max(5, rr), 0, 2 * Math.PI);
      c.fill();
      c.stroke();
      c.setLineDash([]);
      // heading arrow from the centre past the rim
      const hx = Math.cos(p.theta);
      const hy = -Math.sin(p.theta);
      const tip = Math.max(12, rr * 2.2);
      c.strokeStyle = "#fff";
      c.lineWidth = 3;
      this.line(c, sx, sy, sx + hx * tip, sy + hy * tip);
      c.fillStyle = "#fff";
      c.beginPath();
      c.moveTo(sx + hx * (tip + 7), sy + hy * (tip + 7));
      c.lineTo(sx + hx * tip - hy * 5, sy + hy * tip + hx * 5);
      c.lineTo(sx + hx * tip + hy * 5, sy + hy * tip - hx * 5);
      c.closePath();
      c.fill();
      this.drawLabel(c, r, sx, sy, rr);
    }

    drawEllipse(c, p, sx, sy, color) {
      const a = p.cov[0];
      const b = p.cov[1];
      const d = p.cov[4];
      // eigen-decomposition of the 2x2 position covariance [[a, b], [b, d]]
      const tr = (a + d) / 2;
      const disc = Math.sqrt(Math.max(0, ((a - d) / 2) ** 2 + b * b));
      const l1 = tr + disc;
      const l2 = Math.max(0, tr - disc);
      const ang = Math.atan2(l1 - a, b || 1e-12);
      const r1 = Math.sqrt(CHI2_95_2DOF * l1) * this.scale;
      const r2 = Math.sqrt(CHI2_95_2DOF * l2) * this.scale;
      if (!(r1 > 0.5)) return;
      c.save();
      c.translate(sx, sy);
      c.rotate(-(Math.abs(b) < 1e-15 ? (a >= d ? 0 : Math.PI / 2) : ang));
      c.strokeStyle = color;
      c.fillStyle = hexAlpha(color, 0.12);
      c.lineWidth = 1.5;
      c.beginPath();
      c.ellipse(0, 0, r1, Math.max(r2, 0.5), 0, 0, 2 * Math.PI);
      c.fill();
      c.stroke();
      c.restore();
    }

    drawLabel(c, r, sx, sy, rr) {
      const p = r.pose;
      const deg = (p.theta * 180) / Math.PI;
      const lines = [
        `${r.name || r.id}`,
        `(${p.x.toFixed(2)}, ${p.y.toFixed(2)}) m  ${deg.toFixed(1)}°`,
      ];
      if (p.cell !== null && p.cell !== undefined) {
        lines.push(`cell ${p.cell}  p ${p.cell_p === null || p.cell_p === undefined ? "–" : p.cell_p.toFixed(2)}`);
      }
      c.font = "12px sans-serif";
      const w = Math.max(...lines.map((t) => c.measureText(t).width)) + 10;
      const h = lines.length * 15 + 6;
      let lx = sx + rr + 10;
      let ly = sy - h - rr;
      if (lx + w > this.canvas.clientWidth) lx = sx - rr - 10 - w;
      if (ly < 0) ly = sy + rr + 6;
      c.fillStyle = "rgba(13,17,23,0.82)";
      c.fillRect(lx, ly, w, h);
      c.strokeStyle = r.color;
      c.lineWidth = 1;
      c.strokeRect(lx, ly, w, h);
      c.fillStyle = "#fff";
      lines.forEach((t, i) => c.fillText(t, lx + 5, ly + 15 + i * 15));
    }

    drawGoal(c, g) {
      const [sx, sy] = this.toScreen(g.x, g.y);
      c.strokeStyle = g.color || "#fff";
      c.lineWidth = 2.5;
      this.line(c, sx - 8, sy - 8, sx + 8, sy + 8);
      this.line(c, sx - 8, sy + 8, sx + 8, sy - 8);
      if (g.theta !== null && g.theta !== undefined) {
        const L = Math.max(18, 0.5 * this.scale);
        this.line(c, sx, sy, sx + Math.cos(g.theta) * L, sy - Math.sin(g.theta) * L);
      }
    }

    line(c, x0, y0, x1, y1) {
      c.beginPath();
      c.moveTo(x0, y0);
      c.lineTo(x1, y1);
      c.stroke();
    }
  }

  function hexAlpha(hex, alpha) {
    const n = parseInt(hex.slice(1), 16);
    return `rgba(${(n >> 16) & 255},${(n >> 8) & 255},${n & 255},${alpha.toFixed(3)})`;
  }

  window.Robotd = Object.assign(window.Robotd || {}, { MapView });
})();
