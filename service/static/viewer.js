// topomerge viewer: the merged map of one space drawn on a canvas from its JSON (pan, zoom,
// layers, node provenance), and a robot list that scales to a fleet. No dependencies.
// It follows GET /v1/spaces/{space}/events (server-sent events) and reloads on each new
// merged version. Requests use fetch (not EventSource or <img src>) so that a bearer token
// can be sent.
"use strict";

const $ = (selector) => document.querySelector(selector);

const KIND_COLOURS = {
  corner: "#1f6feb", t_junction: "#8250df", x_junction: "#bf3989", dead_end: "#57606a",
  door: "#1a7f37", opening: "#9a6700", room: "#0a7ea4", unknown: "#8c959f",
};
const STATUS_LABEL = { anchored: "anchored", separate: "other frame", unmerged: "not merged" };
const STATUS_ORDER = { anchored: 0, separate: 1, unmerged: 2 };
const LIST_REFRESH_MS = 5000; // seq and last-post times change between merges

const state = {
  space: null,
  token: sessionStorage.getItem("topomerge-token"),
  abort: null,
  generation: 0, // bumped on a space change: answers for an older space are dropped
  merged: null, // MergedMap JSON
  summaries: [], // RobotSummary JSON from /robots
  grid: null, // {width, height, resolution, origin: {x, y, theta}, image: canvas}
  regions: null, // {version, image} or {version, problem}
  layers: { grid: true, regions: false, graph: true, anchors: true, robots: true, labels: false },
  hidden: new Set(), // robots hidden on the map
  component: 0,
  selection: null, // {type: "node" | "robot", id}
  sort: { key: "robot", dir: 1 },
  view: { cx: 0, cy: 0, scale: 10 }, // world point at the canvas centre, CSS px per metre
  fitted: false,
  index: null, // derived from merged; see rebuildIndex
  rows: new Map(), // robot id -> {tr, ...cells}: rows are kept so focus survives updates
  track: null, // the selected robot's path in its component's frame: {id, seq, xy}
  drawQueued: false,
};

// ---------------------------------------------------------------- requests

function headers() {
  return state.token ? { Authorization: `Bearer ${state.token}` } : {};
}

function askForToken() {
  $("#token-form").hidden = false;
  setStatus("a token is needed", "error");
}

async function api(path) {
  const response = await fetch(`/v1/${path}`, { headers: headers() });
  if (response.status === 401 || response.status === 403) {
    askForToken();
    throw new Error("a token is needed");
  }
  return response;
}

function spacePath(path) {
  return `spaces/${encodeURIComponent(state.space)}/${path}`;
}

function setStatus(text, kind) {
  const status = $("#status");
  status.textContent = text;
  status.dataset.state = kind;
}

// ---------------------------------------------------------------- data

function naturalCompare(a, b) {
  return a.localeCompare(b, undefined, { numeric: true });
}

function robotColour(i) {
  return `hsl(${Math.round((i * 137.508) % 360)} 70% 40%)`;
}

/** Everything the drawing and the list need, derived once per merged version. */
function rebuildIndex() {
  const merged = state.merged;
  const ids = new Set(state.summaries.map((s) => s.robot_id));
  for (const r of merged ? merged.robots : []) ids.add(r.robot_id);
  const sorted = [...ids].sort(naturalCompare);
  const colours = new Map(sorted.map((id, i) => [id, robotColour(i)]));
  const statuses = new Map((merged ? merged.robots : []).map((r) => [r.robot_id, r]));
  const c = state.component;
  const nodes = merged ? merged.nodes.filter((n) => n.component === c) : [];
  const nodeAt = new Map(nodes.map((n, i) => [n.id, i]));
  const links = [];
  const degree = new Uint32Array(nodes.length);
  for (const link of merged ? merged.links : []) {
    if (link.component !== c) continue;
    const a = nodeAt.get(link.source);
    const b = nodeAt.get(link.target);
    if (a === undefined || b === undefined) continue;
    links.push({ a, b, robots: link.robots, kind: link.kind });
    degree[a] += 1;
    degree[b] += 1;
  }
  const robotNodes = new Map();
  nodes.forEach((n, i) => {
    for (const ref of n.provenance) {
      if (!robotNodes.has(ref.robot_id)) robotNodes.set(ref.robot_id, []);
      robotNodes.get(ref.robot_id).push(i);
    }
  });
  const byId = new Map((merged ? merged.nodes : []).map((n) => [n.id, n]));
  state.index = { colours, statuses, nodes, nodeAt, links, degree, robotNodes, byId };
  recomputeVisibility();
}

/** A node or link shows when any robot it comes from is shown. */
function recomputeVisibility() {
  const { nodes, links } = state.index;
  const hidden = state.hidden;
  const some = (robots) => hidden.size === 0 || robots.some((id) => !hidden.has(id));
  state.index.nodeVisible = Uint8Array.from(nodes, (n) => some(n.provenance.map((r) => r.robot_id)));
  state.index.linkVisible = Uint8Array.from(links, (l) => some(l.robots));
}

function decodeGrid(json) {
  // nav_msgs/OccupancyGrid JSON (ROS 2 names, data a list) or the wire OccupancyGrid
  // (data base64 of int8); cells row-major from cell (0, 0), -1 unknown, 0..100.
  const info = json.info || json;
  let origin;
  if (info.origin && info.origin.position) {
    const q = info.origin.orientation || { z: 0, w: 1 };
    origin = { x: info.origin.position.x, y: info.origin.position.y,
      theta: 2 * Math.atan2(q.z, q.w) };
  } else {
    origin = { x: 0, y: 0, theta: 0, ...(info.origin || {}) };
  }
  const { width, height, resolution } = info;
  let cells = json.data;
  if (typeof cells === "string") {
    const raw = atob(cells);
    cells = new Int8Array(raw.length);
    for (let i = 0; i < raw.length; i += 1) cells[i] = raw.charCodeAt(i) << 24 >> 24;
  }
  const image = document.createElement("canvas");
  image.width = width;
  image.height = height;
  const ctx = image.getContext("2d");
  const pixels = ctx.createImageData(width, height);
  const px = pixels.data;
  // image row r is grid row r (smallest y first); the y-up drawing transform flips it
  for (let i = 0; i < width * height; i += 1) {
    const v = cells[i];
    const o = 4 * i;
    if (v < 0) { px[o + 3] = 0; continue; }
    const shade = 252 - Math.round(v * 2.1);
    px[o] = shade; px[o + 1] = shade; px[o + 2] = shade; px[o + 3] = 255;
  }
  ctx.putImageData(pixels, 0, 0);
  return { width, height, resolution, origin, image };
}

async function loadGrid(generation) {
  const response = await api(spacePath("map/grid"));
  if (generation !== state.generation) return;
  if (!response.ok) { state.grid = null; return; }
  const grid = decodeGrid(await response.json());
  if (generation === state.generation) state.grid = grid;
}

async function loadRegions() {
  const merged = state.merged;
  if (!merged || !state.layers.regions) return;
  if (state.regions && state.regions.version === merged.version) return;
  const generation = state.generation;
  const version = merged.version;
  state.regions = { version, loading: true };
  showNote("cutting the grid into regions…");
  try {
    const response = await api(spacePath("map/regions.png"));
    if (generation !== state.generation) return;
    if (!response.ok) {
      let problem = `HTTP ${response.status}`;
      try { problem = (await response.json()).detail || problem; } catch (_) { /* not JSON */ }
      state.regions = { version, problem };
      showNote(`regions: ${problem}`);
    } else {
      const image = await createImageBitmap(await response.blob());
      state.regions = { version, image };
      showNote("");
    }
  } catch (error) {
    state.regions = { version, problem: error.message };
    showNote(`regions: ${error.message}`);
  }
  requestDraw();
}

function showNote(text) {
  const note = $("#map-note");
  note.textContent = text;
  note.hidden = !text;
}

let loading = false;
let again = false;

/** Fetch the merged map (and its grid when the version changed) and the robot list. */
async function refresh() {
  if (loading) { again = true; return; }
  loading = true;
  try {
    do {
      again = false;
      await loadOnce();
    } while (again);
  } finally {
    loading = false;
  }
}

async function loadOnce() {
  if (!state.space) return;
  const generation = state.generation;
  const [mapResponse, robotsResponse] = await Promise.all([
    api(spacePath("map")), api(spacePath("robots")),
  ]);
  if (generation !== state.generation) return;
  if (robotsResponse.ok) state.summaries = (await robotsResponse.json()).data;
  let changed = false;
  if (mapResponse.ok) {
    const merged = await mapResponse.json();
    if (generation !== state.generation) return;
    if (!state.merged || merged.version !== state.merged.version) {
      await loadGrid(generation);
      if (generation !== state.generation) return;
      state.merged = merged;
      changed = true;
    }
  }
  if (changed || !state.index) {
    fillComponents();
    rebuildIndex();
    if (state.layers.regions) loadRegions();
  } else {
    // new robots may have posted: they need colours and rows
    rebuildIndex();
  }
  showVersion();
  renderList();
  renderDetails();
  if (changed && state.selection && state.selection.type === "robot") {
    loadTrack(state.selection.id).catch(reportError);
  }
  if (changed && !state.fitted) fit();
  requestDraw();
}

async function refreshList() {
  if (!state.space || !state.index) return;
  const generation = state.generation;
  const response = await api(spacePath("robots"));
  if (!response.ok || generation !== state.generation) return;
  state.summaries = (await response.json()).data;
  if (state.summaries.some((s) => !state.index.colours.has(s.robot_id))) rebuildIndex();
  renderList();
  if (state.selection && state.selection.type === "robot") renderDetails();
}

function showVersion() {
  const merged = state.merged;
  $("#version").textContent = merged ? `version ${merged.version}` : "";
  $("#map-empty").hidden = Boolean(merged && merged.nodes.length + merged.robots.length);
}

function fillComponents() {
  const select = $("#component");
  const components = state.merged ? state.merged.components : [];
  const options = components.map((c) => {
    const n = c.robot_ids.length;
    return new Option(`${c.frame_id} (${n} robot${n === 1 ? "" : "s"})`, String(c.index));
  });
  if (!options.length) options.push(new Option("merged", "0"));
  if (!components.some((c) => c.index === state.component)) state.component = 0;
  select.replaceChildren(...options);
  select.value = String(state.component);
}

// ---------------------------------------------------------------- drawing

function requestDraw() {
  if (state.drawQueued) return;
  state.drawQueued = true;
  requestAnimationFrame(draw);
}

function canvasSize() {
  const canvas = $("#map");
  return { w: canvas.clientWidth, h: canvas.clientHeight };
}

function toScreen(x, y) {
  const { w, h } = canvasSize();
  const v = state.view;
  return [w / 2 + (x - v.cx) * v.scale, h / 2 - (y - v.cy) * v.scale];
}

function toWorld(sx, sy) {
  const { w, h } = canvasSize();
  const v = state.view;
  return [v.cx + (sx - w / 2) / v.scale, v.cy - (sy - h / 2) / v.scale];
}

function robotsInView() {
  const out = [];
  if (!state.merged) return out;
  for (const r of state.merged.robots) {
    if (r.component !== state.component || !r.pose || state.hidden.has(r.robot_id)) continue;
    out.push(r);
  }
  return out;
}

function draw() {
  state.drawQueued = false;
  const canvas = $("#map");
  const dpr = window.devicePixelRatio || 1;
  const { w, h } = canvasSize();
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(h * dpr);
  }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  const index = state.index;
  const v = state.view;
  const layers = state.layers;
  let drawnNodes = 0;
  let drawnTrack = 0;
  const grid = state.component === 0 ? state.grid : null;
  // world (metres, y up) to device pixels
  const s = v.scale * dpr;
  const world = [s, 0, 0, -s, dpr * w / 2 - v.cx * s, dpr * h / 2 + v.cy * s];
  if (grid && layers.grid) {
    ctx.setTransform(...world);
    ctx.translate(grid.origin.x, grid.origin.y);
    ctx.rotate(grid.origin.theta);
    ctx.scale(grid.resolution, grid.resolution);
    // sharp cells when zoomed in, averaged ones (no moire) when a cell is under two pixels
    ctx.imageSmoothingEnabled = s * grid.resolution < 2;
    ctx.drawImage(grid.image, 0, 0);
  }
  const regions = state.regions;
  const drawRegions = Boolean(grid && layers.regions && regions && regions.image
    && regions.version === state.merged.version);
  if (drawRegions) {
    // regions.png: one pixel per cell, top row = largest y
    ctx.setTransform(...world);
    ctx.translate(grid.origin.x, grid.origin.y);
    ctx.rotate(grid.origin.theta);
    ctx.translate(0, grid.height * grid.resolution);
    ctx.scale(grid.resolution, -grid.resolution);
    ctx.imageSmoothingEnabled = s * grid.resolution < 2;
    ctx.globalAlpha = layers.grid ? 0.65 : 1;
    ctx.drawImage(regions.image, 0, 0, grid.width, grid.height);
    ctx.globalAlpha = 1;
  }
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  if (index) {
    const { nodes, links, nodeVisible, linkVisible } = index;
    const n = nodes.length;
    const sx = new Float32Array(n);
    const sy = new Float32Array(n);
    const cx = w / 2 - v.cx * v.scale;
    const cy = h / 2 + v.cy * v.scale;
    for (let i = 0; i < n; i += 1) {
      sx[i] = cx + nodes[i].x * v.scale;
      sy[i] = cy - nodes[i].y * v.scale;
    }
    const onScreen = (i, m) => sx[i] > -m && sx[i] < w + m && sy[i] > -m && sy[i] < h + m;
    const radius = Math.max(2, Math.min(6, v.scale * 0.2));
    if (layers.graph) {
      ctx.beginPath();
      for (let k = 0; k < links.length; k += 1) {
        if (!linkVisible[k]) continue;
        const { a, b } = links[k];
        if (!onScreen(a, 0) && !onScreen(b, 0) && !crosses(sx[a], sy[a], sx[b], sy[b], w, h)) continue;
        ctx.moveTo(sx[a], sy[a]);
        ctx.lineTo(sx[b], sy[b]);
      }
      ctx.strokeStyle = "rgba(36, 66, 120, 0.75)";
      ctx.lineWidth = 1.5;
      ctx.stroke();
      const byKind = new Map();
      for (let i = 0; i < n; i += 1) {
        if (!nodeVisible[i]) continue;
        drawnNodes += 1;
        if (!onScreen(i, radius)) continue;
        const kind = nodes[i].kind;
        if (!byKind.has(kind)) byKind.set(kind, []);
        byKind.get(kind).push(i);
      }
      for (const [kind, members] of byKind) {
        ctx.beginPath();
        for (const i of members) {
          ctx.moveTo(sx[i] + radius, sy[i]);
          ctx.arc(sx[i], sy[i], radius, 0, 2 * Math.PI);
        }
        ctx.fillStyle = KIND_COLOURS[kind] || KIND_COLOURS.unknown;
        ctx.fill();
      }
    }
    if (layers.anchors) {
      ctx.beginPath();
      for (let i = 0; i < n; i += 1) {
        if (!nodes[i].anchor || !nodeVisible[i] || !onScreen(i, 10)) continue;
        ctx.moveTo(sx[i] + radius + 3, sy[i]);
        ctx.arc(sx[i], sy[i], radius + 3, 0, 2 * Math.PI);
      }
      ctx.strokeStyle = "#d4570b";
      ctx.lineWidth = 2;
      ctx.stroke();
    }
    const sel = state.selection;
    if (sel && sel.type === "robot" && index.robotNodes.has(sel.id)) {
      // the selected robot's nodes, in its colour
      ctx.beginPath();
      for (const i of index.robotNodes.get(sel.id)) {
        if (!onScreen(i, 10)) continue;
        ctx.moveTo(sx[i] + radius + 2, sy[i]);
        ctx.arc(sx[i], sy[i], radius + 2, 0, 2 * Math.PI);
      }
      ctx.strokeStyle = index.colours.get(sel.id);
      ctx.lineWidth = 2.5;
      ctx.stroke();
    }
    if (sel && sel.type === "node" && index.nodeAt.has(sel.id)) {
      const i = index.nodeAt.get(sel.id);
      ctx.beginPath();
      ctx.arc(sx[i], sy[i], radius + 7, 0, 2 * Math.PI);
      ctx.strokeStyle = "#0969da";
      ctx.lineWidth = 3;
      ctx.stroke();
    }
    if (layers.robots) drawnTrack = drawRobots(ctx, w, h);
    if (layers.labels) drawLabels(ctx, sx, sy, w, h, onScreen);
  }
  drawScale(w);
  canvas.dataset.version = state.merged ? String(state.merged.version) : "";
  canvas.dataset.grid = grid && layers.grid ? "yes" : "no";
  canvas.dataset.regions = drawRegions ? "yes" : "no";
  canvas.dataset.drawnNodes = String(drawnNodes);
  canvas.dataset.track = String(drawnTrack);
  canvas.dataset.layers = Object.keys(layers).filter((k) => layers[k]).join(" ");
  describeMap(drawnNodes);
}

function crosses(x0, y0, x1, y1, w, h) {
  // a link with both ends off screen may still cross it: test its bounding box
  return Math.max(x0, x1) >= 0 && Math.min(x0, x1) <= w && Math.max(y0, y1) >= 0 && Math.min(y0, y1) <= h;
}

function drawRobots(ctx, w, h) {
  const sel = state.selection;
  const track = state.track;
  let drawnTrack = 0;
  if (track && sel && sel.type === "robot" && sel.id === track.id && track.xy.length >= 4
      && track.component === state.component && !state.hidden.has(track.id)) {
    drawnTrack = track.xy.length / 2;
    ctx.beginPath();
    for (let i = 0; i < track.xy.length; i += 2) {
      const [x, y] = toScreen(track.xy[i], track.xy[i + 1]);
      if (i === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
    }
    ctx.strokeStyle = state.index.colours.get(track.id) || "#000";
    ctx.lineWidth = 2.5;
    ctx.globalAlpha = 0.85;
    ctx.stroke();
    ctx.globalAlpha = 1;
  }
  for (const r of robotsInView()) {
    const [x, y] = toScreen(r.pose.x, r.pose.y);
    if (x < -20 || x > w + 20 || y < -20 || y > h + 20) continue;
    const selected = sel && sel.type === "robot" && sel.id === r.robot_id;
    const size = selected ? 13 : 9;
    const t = -r.pose.theta; // screen y points down
    ctx.save();
    ctx.translate(x, y);
    ctx.rotate(t);
    ctx.beginPath();
    ctx.moveTo(size, 0);
    ctx.lineTo(-size * 0.7, size * 0.65);
    ctx.lineTo(-size * 0.35, 0);
    ctx.lineTo(-size * 0.7, -size * 0.65);
    ctx.closePath();
    ctx.fillStyle = state.index.colours.get(r.robot_id) || "#000";
    ctx.strokeStyle = selected ? "#0969da" : "#fff";
    ctx.lineWidth = selected ? 3 : 1.5;
    ctx.fill();
    ctx.stroke();
    ctx.restore();
  }
  return drawnTrack;
}

function drawLabels(ctx, sx, sy, w, h, onScreen) {
  ctx.font = "11px system-ui, sans-serif";
  ctx.lineWidth = 3;
  ctx.strokeStyle = "rgba(255, 255, 255, 0.85)";
  ctx.fillStyle = "#1f2328";
  const { nodes, nodeVisible } = state.index;
  let budget = 400; // more labels than this are unreadable anyway
  if (state.layers.graph && state.view.scale >= 12) {
    for (let i = 0; i < nodes.length && budget > 0; i += 1) {
      if (!nodeVisible[i] || !onScreen(i, 0)) continue;
      ctx.strokeText(nodes[i].id, sx[i] + 6, sy[i] - 5);
      ctx.fillText(nodes[i].id, sx[i] + 6, sy[i] - 5);
      budget -= 1;
    }
  }
  if (state.layers.robots) {
    ctx.font = "600 12px system-ui, sans-serif";
    for (const r of robotsInView()) {
      const [x, y] = toScreen(r.pose.x, r.pose.y);
      if (x < 0 || x > w || y < 0 || y > h) continue;
      ctx.strokeText(r.robot_id, x + 10, y + 14);
      ctx.fillText(r.robot_id, x + 10, y + 14);
    }
  }
}

function drawScale(w) {
  // a bar of 1, 2 or 5 x 10^k metres, about a sixth of the width
  const target = w / 6 / state.view.scale;
  const power = 10 ** Math.floor(Math.log10(target));
  const metres = [5, 2, 1].map((m) => m * power).find((m) => m <= target) || power;
  const bar = $("#scale");
  bar.querySelector("i").style.width = `${metres * state.view.scale}px`;
  bar.querySelector("span").textContent = metres >= 1 ? `${metres} m` : `${metres * 100} cm`;
}

function describeMap(drawnNodes) {
  const canvas = $("#map");
  const merged = state.merged;
  if (!merged) {
    canvas.setAttribute("aria-label", "merged map: nothing to show yet");
    return;
  }
  const frame = $("#component").selectedOptions[0]?.textContent || "merged";
  const robots = robotsInView().length;
  canvas.setAttribute("aria-label", `merged map version ${merged.version}, frame ${frame}: `
    + `${drawnNodes} nodes, ${state.index.links.length} links, ${robots} robots drawn`);
}

// ---------------------------------------------------------------- view

function bounds() {
  let x0 = Infinity; let y0 = Infinity; let x1 = -Infinity; let y1 = -Infinity;
  const add = (x, y) => { x0 = Math.min(x0, x); y0 = Math.min(y0, y); x1 = Math.max(x1, x); y1 = Math.max(y1, y); };
  if (state.index) {
    state.index.nodes.forEach((n, i) => { if (state.index.nodeVisible[i]) add(n.x, n.y); });
  }
  for (const r of robotsInView()) add(r.pose.x, r.pose.y);
  const grid = state.grid;
  if (grid && state.component === 0 && state.layers.grid) {
    // the grid's four corners (its origin may be rotated)
    const c = Math.cos(grid.origin.theta);
    const s = Math.sin(grid.origin.theta);
    const gw = grid.width * grid.resolution;
    const gh = grid.height * grid.resolution;
    for (const [u, v] of [[0, 0], [gw, 0], [0, gh], [gw, gh]]) {
      add(grid.origin.x + c * u - s * v, grid.origin.y + s * u + c * v);
    }
  }
  return Number.isFinite(x0) ? { x0, y0, x1, y1 } : null;
}

function fit() {
  const b = bounds();
  const { w, h } = canvasSize();
  if (!b || !w || !h) return;
  const bw = Math.max(b.x1 - b.x0, 2);
  const bh = Math.max(b.y1 - b.y0, 2);
  state.view = { cx: (b.x0 + b.x1) / 2, cy: (b.y0 + b.y1) / 2,
    scale: Math.min((w - 60) / bw, (h - 60) / bh) };
  state.fitted = true;
  requestDraw();
}

function zoomAt(factor, sx, sy) {
  const [wx, wy] = toWorld(sx, sy);
  const scale = Math.min(400, Math.max(0.02, state.view.scale * factor));
  const { w, h } = canvasSize();
  state.view = { scale, cx: wx - (sx - w / 2) / scale, cy: wy + (sy - h / 2) / scale };
  requestDraw();
}

function centreOn(x, y) {
  state.view = { ...state.view, cx: x, cy: y };
  state.view.scale = Math.max(state.view.scale, 12);
  requestDraw();
}

function hitTest(sx, sy) {
  let best = null;
  let bestD = 100; // 10 px, squared
  const index = state.index;
  if (!index) return null;
  if (state.layers.graph || state.layers.anchors) {
    index.nodes.forEach((n, i) => {
      if (!index.nodeVisible[i]) return;
      if (!state.layers.graph && !n.anchor) return;
      const [x, y] = toScreen(n.x, n.y);
      const d = (x - sx) ** 2 + (y - sy) ** 2;
      if (d < bestD) { bestD = d; best = { type: "node", id: n.id }; }
    });
  }
  if (state.layers.robots) {
    for (const r of robotsInView()) {
      const [x, y] = toScreen(r.pose.x, r.pose.y);
      const d = (x - sx) ** 2 + (y - sy) ** 2;
      if (d < bestD) { bestD = d; best = { type: "robot", id: r.robot_id }; }
    }
  }
  return best;
}

/** Select a robot from the list (or a details link): pan to it when it is off the map. */
function selectRobot(id) {
  select({ type: "robot", id });
  const status = state.index && state.index.statuses.get(id);
  if (!status || !status.pose || status.component !== state.component) return;
  const [x, y] = toScreen(status.pose.x, status.pose.y);
  const { w, h } = canvasSize();
  if (x < 20 || x > w - 20 || y < 20 || y > h - 20) {
    state.view = { ...state.view, cx: status.pose.x, cy: status.pose.y };
    requestDraw();
  }
}

function select(selection) {
  state.selection = selection;
  if (selection && selection.type === "robot") loadTrack(selection.id).catch(reportError);
  renderDetails();
  for (const [id, row] of state.rows) {
    row.tr.classList.toggle("selected", Boolean(selection && selection.type === "robot" && selection.id === id));
  }
  requestDraw();
}

/** The selected robot's own path (from its latest map), placed with its merged pose. */
async function loadTrack(id) {
  const status = state.index && state.index.statuses.get(id);
  if (!status || !status.pose) { state.track = null; return; }
  if (state.track && state.track.id === id && state.track.seq === status.seq
      && state.track.pose === status.pose) return;
  const generation = state.generation;
  const response = await api(spacePath(`robots/${encodeURIComponent(id)}/map`));
  if (!response.ok || generation !== state.generation) return;
  const robotMap = await response.json();
  const pose = status.pose;
  const c = Math.cos(pose.theta);
  const s = Math.sin(pose.theta);
  const path = robotMap.trajectory || [];
  const xy = new Float64Array(2 * path.length);
  path.forEach((p, i) => {
    xy[2 * i] = pose.x + c * p.x - s * p.y;
    xy[2 * i + 1] = pose.y + s * p.x + c * p.y;
  });
  state.track = { id, seq: status.seq, pose, component: status.component, xy };
  requestDraw();
}

// ---------------------------------------------------------------- the robot list

function robotEntries() {
  const statuses = state.index ? state.index.statuses : new Map();
  const entries = new Map();
  for (const s of state.summaries) entries.set(s.robot_id, { id: s.robot_id, summary: s, status: statuses.get(s.robot_id) || null });
  for (const [id, status] of statuses) if (!entries.has(id)) entries.set(id, { id, summary: null, status });
  for (const e of entries.values()) {
    e.kind = !e.status ? "unmerged" : e.status.anchored ? "anchored" : "separate";
    const posted = e.summary ? e.summary.seq : e.status.seq;
    e.seq = posted;
    e.mergedSeq = e.status ? e.status.seq : null;
    e.pending = e.mergedSeq === null || e.mergedSeq < posted;
    e.reason = (e.status && e.status.reason) || (e.summary && e.summary.reason) || "";
    e.code = (e.status && e.status.reason_code) || (e.summary && e.summary.reason_code) || "";
    const conf = e.status ? e.status.confidence : e.summary ? e.summary.confidence : null;
    e.confidence = typeof conf === "number" ? conf : null;
  }
  return [...entries.values()];
}

function matches(entry, terms, statusFilter) {
  if (statusFilter === "pending" ? !entry.pending : statusFilter && entry.kind !== statusFilter) return false;
  if (!terms.length) return true;
  const text = `${entry.id} ${STATUS_LABEL[entry.kind]} ${entry.code} ${entry.reason}`.toLowerCase();
  return terms.every((t) => text.includes(t));
}

function sortEntries(entries) {
  const { key, dir } = state.sort;
  const by = {
    robot: (a, b) => naturalCompare(a.id, b.id),
    status: (a, b) => STATUS_ORDER[a.kind] - STATUS_ORDER[b.kind] || naturalCompare(a.code, b.code),
    seq: (a, b) => a.seq - b.seq,
    confidence: (a, b) => (a.confidence ?? -1) - (b.confidence ?? -1),
  }[key];
  return entries.sort((a, b) => dir * by(a, b) || naturalCompare(a.id, b.id));
}

function listed() {
  const terms = $("#robot-filter").value.toLowerCase().split(/\s+/).filter(Boolean);
  const statusFilter = $("#status-filter").value;
  const all = robotEntries();
  return { all, shown: sortEntries(all.filter((e) => matches(e, terms, statusFilter))) };
}

function makeRow(id) {
  // one <tbody> per robot: its figures on the first row, its reason across the second
  const group = document.createElement("tbody");
  group.className = "robot";
  group.dataset.robotId = id;
  const tr = document.createElement("tr");
  const why = document.createElement("tr");
  why.className = "why";
  const show = document.createElement("input");
  show.type = "checkbox";
  show.setAttribute("aria-label", `show ${id} on the map`);
  show.addEventListener("change", () => {
    if (show.checked) state.hidden.delete(id); else state.hidden.add(id);
    visibilityChanged();
  });
  const name = document.createElement("button");
  name.type = "button";
  name.className = "linkish robot-name";
  const swatch = document.createElement("span");
  swatch.className = "swatch";
  swatch.setAttribute("aria-hidden", "true");
  const label = document.createElement("span");
  label.className = "robot-id";
  label.textContent = id;
  name.append(swatch, label);
  name.addEventListener("click", () => selectRobot(id));
  const badge = document.createElement("span");
  const code = document.createElement("span");
  code.className = "code";
  const cells = [0, 1, 2, 3, 4].map(() => document.createElement("td"));
  cells[0].append(show);
  cells[1].append(name);
  cells[2].append(badge);
  cells[3].className = "num";
  cells[4].className = "num";
  tr.append(...cells);
  const reason = document.createElement("td");
  reason.colSpan = 4;
  reason.className = "reason";
  why.append(document.createElement("td"), reason);
  reason.prepend(code);
  const text = document.createElement("span");
  reason.append(text);
  group.append(tr, why);
  group.addEventListener("click", (event) => {
    if (event.target === show || event.target.closest("button")) return;
    selectRobot(id);
  });
  return { tr: group, show, swatch, reason: text, reasonCell: reason, badge, code, seq: cells[3], conf: cells[4] };
}

function renderList() {
  const { all, shown } = listed();
  const rows = state.rows;
  const present = new Set(all.map((e) => e.id));
  for (const id of [...rows.keys()]) if (!present.has(id)) { rows.get(id).tr.remove(); rows.delete(id); }
  const colours = state.index ? state.index.colours : new Map();
  const sel = state.selection;
  for (const e of shown) {
    if (!rows.has(e.id)) rows.set(e.id, makeRow(e.id));
    const row = rows.get(e.id);
    row.tr.dataset.anchored = String(e.kind === "anchored");
    row.tr.dataset.status = e.kind;
    row.tr.classList.toggle("selected", Boolean(sel && sel.type === "robot" && sel.id === e.id));
    row.tr.classList.toggle("hidden-on-map", state.hidden.has(e.id));
    row.show.checked = !state.hidden.has(e.id);
    row.swatch.style.background = colours.get(e.id) || "#fff";
    setText(row.reason, e.reason);
    row.reasonCell.title = e.code ? `${e.code}: ${e.reason}` : e.reason;
    row.badge.className = `badge ${e.kind}`;
    setText(row.badge, e.kind === "separate" && e.status ? `frame ${e.status.component}` : STATUS_LABEL[e.kind]);
    setText(row.code, e.code);
    setText(row.seq, e.pending && e.mergedSeq !== null ? `${e.seq}*` : String(e.seq));
    row.seq.title = e.mergedSeq === null ? "not merged yet" : `posted ${e.seq}, merged ${e.mergedSeq}`;
    row.seq.classList.toggle("pending", e.pending);
    setText(row.conf, e.confidence === null ? "–" : e.confidence.toFixed(2));
  }
  // reorder only when the order changed, so that a focused checkbox keeps its focus
  const table = $("#robots");
  const wanted = shown.map((e) => rows.get(e.id).tr);
  const current = [...table.querySelectorAll("tbody.robot")];
  if (wanted.length !== current.length || wanted.some((tr, i) => tr !== current[i])) {
    for (const group of current) group.remove();
    table.append(...wanted);
  }
  const anchored = all.filter((e) => e.kind === "anchored").length;
  $("#robot-count").textContent = shown.length === all.length
    ? `${all.length} · ${anchored} anchored`
    : `${shown.length} of ${all.length} · ${anchored} anchored`;
}

function setText(element, text) {
  if (element.textContent !== text) element.textContent = text;
}

function visibilityChanged() {
  if (state.index) recomputeVisibility();
  renderList();
  requestDraw();
}

// ---------------------------------------------------------------- details

function el(tag, props = {}, ...children) {
  const node = document.createElement(tag);
  Object.assign(node, props);
  node.append(...children);
  return node;
}

function dl(pairs) {
  const list = el("dl");
  for (const [term, value] of pairs) {
    if (value === null || value === undefined || value === "") continue;
    list.append(el("dt", { textContent: term }), el("dd", {}, value));
  }
  return list;
}

function robotButton(id, suffix = "") {
  const colour = state.index ? state.index.colours.get(id) : null;
  const button = el("button", { type: "button", className: "linkish" },
    el("span", { className: "swatch", style: `background:${colour || "#fff"}` }), id + suffix);
  button.addEventListener("click", () => selectRobot(id));
  return button;
}

function action(text, handler) {
  const button = el("button", { type: "button", textContent: text });
  button.addEventListener("click", handler);
  return button;
}

function fmt(value, digits = 2) {
  return Number(value).toFixed(digits);
}

function renderDetails() {
  const body = $("#details-body");
  const sel = state.selection;
  if (!sel || !state.index) {
    delete body.dataset.selection;
    body.replaceChildren(el("p", { className: "hint",
      textContent: "Click a node or a robot on the map, or a robot in the list." }));
    return;
  }
  const fresh = el("div", {}, ...(sel.type === "node" ? nodeDetails(sel.id) : robotDetails(sel.id)));
  // a live region: replace it only when what it says changed, so that a merge that leaves
  // the selection as it was is not read out again
  if (fresh.textContent !== body.textContent || body.dataset.selection !== `${sel.type}:${sel.id}`) {
    body.replaceChildren(...fresh.childNodes);
    body.dataset.selection = `${sel.type}:${sel.id}`;
  }
}

function nodeDetails(id) {
  const node = state.index.byId.get(id);
  if (!node) return [el("p", { className: "hint", textContent: `node ${id} is not in this version` })];
  const i = state.index.nodeAt.get(id);
  const robots = [...new Set(node.provenance.map((r) => r.robot_id))];
  const items = node.provenance.map((ref) => el("li", {}, robotButton(ref.robot_id), ` node ${ref.node_id}`));
  const actions = el("div", { className: "actions" },
    action("show only these robots", () => { solo(robots); }),
    action("centre", () => centreOn(node.x, node.y)));
  return [
    el("h3", { className: "visually-hidden", textContent: `node ${node.id}` }),
    el("p", {}, el("strong", { textContent: node.id }), ` · ${node.kind.replace("_", "-")}`,
      node.anchor ? " · anchor" : ""),
    dl([
      ["position", `${fmt(node.x)}, ${fmt(node.y)} m`],
      ["frame", frameName(node.component)],
      ["exits", String(node.exits.length)],
      ["links", i === undefined ? "" : String(state.index.degree[i])],
      ["detections", String(node.detections)],
      ["visits", String(node.visits)],
    ]),
    el("p", { id: "provenance-title", textContent:
      `fuses ${node.provenance.length} node${node.provenance.length === 1 ? "" : "s"} of `
      + `${robots.length} robot${robots.length === 1 ? "" : "s"}:` }),
    el("ul", { id: "provenance" }, ...items),
    actions,
  ];
}

function frameName(component) {
  const c = state.merged && state.merged.components.find((x) => x.index === component);
  return c ? c.frame_id : component === 0 ? "merged" : `merged/${component}`;
}

function robotDetails(id) {
  const entry = robotEntries().find((e) => e.id === id);
  if (!entry) return [el("p", { className: "hint", textContent: `robot ${id} is not in this space` })];
  const status = entry.status;
  const summary = entry.summary;
  const pose = status && status.pose ? `${fmt(status.pose.x)}, ${fmt(status.pose.y)} m, ${fmt(status.pose.theta)} rad` : "";
  // a clock time, not "n s ago": the details are a live region and must not tick
  const age = summary ? new Date(summary.received_at * 1000).toLocaleTimeString() : "";
  const nodes = state.index.robotNodes.get(id);
  const anchors = status ? status.anchors : [];
  const parts = [
    el("p", {}, el("span", { className: "swatch", style: `background:${state.index.colours.get(id)}` }),
      el("strong", { textContent: id }), " ",
      el("span", { className: `badge ${entry.kind}`, textContent: STATUS_LABEL[entry.kind] })),
    entry.reason ? el("p", { textContent: entry.reason }) : "",
    dl([
      ["reason code", entry.code ? el("code", { textContent: entry.code }) : ""],
      ["seq", entry.mergedSeq === null ? `${entry.seq} (not merged yet)`
        : entry.mergedSeq === entry.seq ? String(entry.seq) : `${entry.seq} posted, ${entry.mergedSeq} merged`],
      ["last post", age],
      ["frame", status ? frameName(status.component) : ""],
      ["pose", pose],
      ["confidence", entry.confidence === null ? "" : fmt(entry.confidence)],
      ["joined via", status && status.anchored_to ? robotButton(status.anchored_to) : ""],
      ["nodes here", status && status.component === state.component ? String(nodes ? nodes.length : 0) : ""],
      ["grid", summary ? (summary.has_grid ? "sent" : "none") : ""],
    ]),
  ];
  if (anchors.length) {
    const shown = anchors.slice(0, 12).map((a) => el("li", {},
      `${a.node_id} ↔ `, robotButton(a.other_robot_id, ` ${a.other_node_id}`), ` (${fmt(a.residual_m)} m)`));
    if (anchors.length > 12) shown.push(el("li", { textContent: `and ${anchors.length - 12} more` }));
    parts.push(el("p", { textContent: `${anchors.length} anchoring landmark${anchors.length === 1 ? "" : "s"}:` }),
      el("ul", {}, ...shown));
  }
  const actions = el("div", { className: "actions" });
  if (status && status.pose && status.component === state.component) {
    actions.append(action("centre", () => centreOn(status.pose.x, status.pose.y)));
  } else if (status && status.component !== state.component) {
    actions.append(action(`view ${frameName(status.component)}`, () => setComponent(status.component)));
  }
  actions.append(action("show only this robot", () => solo([id])));
  if (state.hidden.size) actions.append(action("show all robots", () => { state.hidden.clear(); visibilityChanged(); }));
  parts.push(actions);
  return parts;
}

function solo(ids) {
  const keep = new Set(ids);
  state.hidden = new Set(robotEntries().map((e) => e.id).filter((id) => !keep.has(id)));
  visibilityChanged();
  renderDetails();
}

function setComponent(component) {
  state.component = component;
  $("#component").value = String(component);
  rebuildIndex();
  fit();
  renderDetails();
}

// ---------------------------------------------------------------- events (SSE over fetch)

function parseEvents(buffer, handle) {
  let cut;
  while ((cut = buffer.indexOf("\n\n")) >= 0) {
    const block = buffer.slice(0, cut);
    buffer = buffer.slice(cut + 2);
    let name = "message";
    const data = [];
    for (const line of block.split("\n")) {
      if (line.startsWith("event:")) name = line.slice(6).trim();
      else if (line.startsWith("data:")) data.push(line.slice(5).trim());
    }
    if (name === "merged" && data.length) handle(JSON.parse(data.join("\n")));
  }
  return buffer;
}

async function follow() {
  if (state.abort) state.abort.abort();
  const controller = new AbortController();
  state.abort = controller;
  let delay = 1000;
  while (!controller.signal.aborted) {
    try {
      const response = await fetch(`/v1/${spacePath("events")}`, { headers: headers(), signal: controller.signal });
      if (response.status === 401 || response.status === 403) { askForToken(); return; }
      if (!response.ok) throw new Error(`events: HTTP ${response.status}`);
      setStatus("live", "live");
      delay = 1000;
      const reader = response.body.getReader();
      const decoder = new TextDecoder();
      let buffer = "";
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        buffer = parseEvents(buffer + decoder.decode(value, { stream: true }), (event) => {
          if (!state.merged || event.version !== state.merged.version) refresh().catch(reportError);
        });
      }
    } catch (error) {
      if (controller.signal.aborted) return;
      setStatus(`reconnecting (${error.message})`, "error");
    }
    await new Promise((resolve) => setTimeout(resolve, delay));
    delay = Math.min(2 * delay, 15000);
  }
}

function reportError(error) {
  if (error.message !== "a token is needed") console.error(error);
}

// ---------------------------------------------------------------- start and controls

async function loadSpaces() {
  const response = await api("spaces");
  const spaces = (await response.json()).data.map((s) => s.name);
  const select = $("#space");
  select.replaceChildren(...spaces.map((name) => new Option(name, name)));
  const wanted = new URLSearchParams(location.search).get("space");
  state.space = spaces.includes(wanted) ? wanted : wanted || spaces[0] || null;
  if (state.space && !spaces.includes(state.space)) select.add(new Option(state.space, state.space));
  if (state.space) select.value = state.space;
}

function linkDownloads() {
  for (const a of document.querySelectorAll("#downloads a[data-href]")) {
    a.href = `/v1/${spacePath(a.dataset.href)}`;
  }
}

function resetSpace() {
  state.generation += 1;
  state.merged = null;
  state.summaries = [];
  state.grid = null;
  state.regions = null;
  state.index = null;
  state.selection = null;
  state.hidden.clear();
  state.component = 0;
  state.fitted = false;
  state.rows.clear();
  for (const group of document.querySelectorAll("#robots tbody.robot")) group.remove();
  showNote("");
  showVersion();
  renderDetails();
  requestDraw();
}

async function start() {
  try {
    await loadSpaces();
  } catch (error) {
    setStatus(error.message, "error");
    return;
  }
  if (!state.space) {
    setStatus("no spaces yet: post a map first", "error");
    setTimeout(start, 3000);
    return;
  }
  linkDownloads();
  refresh().catch(reportError);
  follow();
}

function fillLegend() {
  const items = Object.entries(KIND_COLOURS).map(([kind, colour]) => el("li", {},
    el("span", { className: "swatch", style: `background:${colour}` }), kind.replace("_", "-")));
  items.push(
    el("li", {}, el("span", { className: "swatch ring" }), "anchor"),
    el("li", {}, el("span", { className: "arrow", textContent: "➤" }), "robot frame (its colour)"),
    el("li", {}, el("span", { className: "swatch cell-free" }), "free"),
    el("li", {}, el("span", { className: "swatch cell-occupied" }), "occupied"),
  );
  $("#legend ul").replaceChildren(...items);
}

function installControls() {
  fillLegend();
  $("#space").addEventListener("change", (event) => {
    state.space = event.target.value;
    history.replaceState(null, "", `?space=${encodeURIComponent(state.space)}`);
    resetSpace();
    linkDownloads();
    refresh().catch(reportError);
    follow();
  });
  $("#token-form").addEventListener("submit", (event) => {
    event.preventDefault();
    state.token = $("#token").value.trim() || null;
    if (state.token) sessionStorage.setItem("topomerge-token", state.token);
    $("#token-form").hidden = true;
    start();
  });
  for (const box of document.querySelectorAll("#layers input[data-layer]")) {
    box.checked = state.layers[box.dataset.layer];
    box.addEventListener("change", () => {
      state.layers[box.dataset.layer] = box.checked;
      if (box.dataset.layer === "regions" && box.checked) loadRegions();
      if (box.dataset.layer === "regions" && !box.checked) showNote("");
      requestDraw();
    });
  }
  $("#component").addEventListener("change", (event) => setComponent(Number(event.target.value)));
  $("#zoom-in").addEventListener("click", () => { const { w, h } = canvasSize(); zoomAt(1.5, w / 2, h / 2); });
  $("#zoom-out").addEventListener("click", () => { const { w, h } = canvasSize(); zoomAt(1 / 1.5, w / 2, h / 2); });
  $("#zoom-fit").addEventListener("click", fit);
  $("#find-node").addEventListener("submit", (event) => {
    event.preventDefault();
    findNode($("#node-query").value.trim());
  });
  $("#robot-filter").addEventListener("input", renderList);
  $("#status-filter").addEventListener("change", renderList);
  $("#show-listed").addEventListener("click", () => {
    for (const e of listed().shown) state.hidden.delete(e.id);
    visibilityChanged();
  });
  $("#hide-listed").addEventListener("click", () => {
    for (const e of listed().shown) state.hidden.add(e.id);
    visibilityChanged();
  });
  for (const button of document.querySelectorAll("#robots th button[data-sort]")) {
    button.addEventListener("click", () => {
      const key = button.dataset.sort;
      state.sort = { key, dir: state.sort.key === key ? -state.sort.dir : key === "robot" ? 1 : -1 };
      for (const th of document.querySelectorAll("#robots th")) th.removeAttribute("aria-sort");
      button.parentElement.setAttribute("aria-sort", state.sort.dir > 0 ? "ascending" : "descending");
      renderList();
    });
  }
  installPointer();
  new ResizeObserver(() => requestDraw()).observe($("#viewport"));
  setInterval(() => { refreshList().catch(() => {}); }, LIST_REFRESH_MS);
}

function findNode(query) {
  if (!query || !state.merged) return;
  let node = state.index.byId.get(query);
  if (!node) {
    // "robot/node" or a robot's own node id: the merged node that fuses it
    const [robot, own] = query.includes("/") ? query.split("/", 2) : [null, query];
    node = state.merged.nodes.find((n) => n.provenance.some((r) => r.node_id === own && (!robot || r.robot_id === robot)));
  }
  if (!node) { showNote(`no node ${query}`); return; }
  showNote("");
  if (node.component !== state.component) setComponent(node.component);
  select({ type: "node", id: node.id });
  centreOn(node.x, node.y);
}

let hoverAt = null;

/** The world point under the pointer, and the node or robot a click there would pick. */
function hover(sx, sy) {
  const first = hoverAt === null;
  hoverAt = [sx, sy];
  if (!first) return;
  requestAnimationFrame(() => {
    const [x, y] = hoverAt;
    hoverAt = null;
    const [wx, wy] = toWorld(x, y);
    const hit = hitTest(x, y);
    let what = "";
    if (hit && hit.type === "node") what = ` · ${hit.id} (${state.index.byId.get(hit.id).kind.replace("_", "-")})`;
    else if (hit) what = ` · ${hit.id}`;
    $("#cursor").textContent = `${fmt(wx, 1)}, ${fmt(wy, 1)} m${what}`;
    $("#map").style.cursor = hit ? "pointer" : "";
  });
}

function installPointer() {
  const canvas = $("#map");
  let drag = null;
  canvas.addEventListener("pointerdown", (event) => {
    if (event.button !== 0) return;
    canvas.setPointerCapture(event.pointerId);
    canvas.style.cursor = "";
    drag = { x: event.offsetX, y: event.offsetY, moved: false, view: { ...state.view } };
  });
  canvas.addEventListener("pointermove", (event) => {
    if (!drag) { hover(event.offsetX, event.offsetY); return; }
    const dx = event.offsetX - drag.x;
    const dy = event.offsetY - drag.y;
    if (!drag.moved && dx * dx + dy * dy < 16) return;
    drag.moved = true;
    canvas.classList.add("dragging");
    state.view = { ...drag.view, cx: drag.view.cx - dx / drag.view.scale, cy: drag.view.cy + dy / drag.view.scale };
    requestDraw();
  });
  canvas.addEventListener("pointerup", (event) => {
    if (!drag) return;
    const clicked = !drag.moved;
    drag = null;
    canvas.classList.remove("dragging");
    if (clicked) select(hitTest(event.offsetX, event.offsetY));
  });
  canvas.addEventListener("pointercancel", () => { drag = null; canvas.classList.remove("dragging"); });
  canvas.addEventListener("wheel", (event) => {
    event.preventDefault();
    zoomAt(Math.exp(-event.deltaY * 0.0015), event.offsetX, event.offsetY);
  }, { passive: false });
  canvas.addEventListener("keydown", (event) => {
    const step = 60 / state.view.scale;
    const { w, h } = canvasSize();
    const moves = { ArrowLeft: [-step, 0], ArrowRight: [step, 0], ArrowUp: [0, step], ArrowDown: [0, -step] };
    if (moves[event.key]) {
      state.view = { ...state.view, cx: state.view.cx + moves[event.key][0], cy: state.view.cy + moves[event.key][1] };
      requestDraw();
    } else if (event.key === "+" || event.key === "=") zoomAt(1.25, w / 2, h / 2);
    else if (event.key === "-") zoomAt(0.8, w / 2, h / 2);
    else if (event.key === "0") fit();
    else if (event.key === "Escape") select(null);
    else return;
    event.preventDefault();
  });
}

// For tests and the console: where a node is drawn, in page (CSS) pixels.
window.topomergeViewer = {
  nodeOnPage(id) {
    const i = state.index ? state.index.nodeAt.get(id) : undefined;
    if (i === undefined) return null;
    const node = state.index.nodes[i];
    const [x, y] = toScreen(node.x, node.y);
    const rect = $("#map").getBoundingClientRect();
    return [rect.left + x, rect.top + y];
  },
  view: () => ({ ...state.view }),
  /** Draw now; returns the milliseconds it took. */
  redraw() {
    const started = performance.now();
    draw();
    return performance.now() - started;
  },
};

installControls();
start();
