// rigd's viewer: a single page over the HTTP API (/v1), no framework, no build step.
// Pages (hash routes): #/ rig, #/capture, #/captures, #/captures/{id}, #/reconstruct.
// The page never weakens the API: it sends the bearer token only with mutating requests,
// asks for it once per browser session when the API answers 401, and shows every refusal.
'use strict';

// ---------- DOM helpers ----------

/** Builds an element; attributes starting with "on" are listeners; text is never HTML. */
function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith('on')) e.addEventListener(k.slice(2), v);
    else if (k === 'class') e.className = v;
    // Through the CSSOM: the policy blocks style attributes, not style properties.
    else if (k === 'style') e.style.cssText = v;
    else if (k === 'dataset') Object.assign(e.dataset, v);
    else e.setAttribute(k, v === true ? '' : String(v));
  }
  for (const c of children.flat()) {
    if (c === undefined || c === null || c === false) continue;
    e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return e;
}
const $ = (sel, root) => (root || document).querySelector(sel);
/** Replaces a node's children, leaving out the null and false of conditional parts. */
function fill(node, ...kids) {
  node.replaceChildren(...kids.flat().filter((k) => k !== null && k !== undefined && k !== false));
}

function kvTable(rows) {
  // Long values (hashes, paths) are cut, whole in the tooltip.
  const cell = (v) => typeof v === 'string' && v.length > 48 ? el('span', { title: v }, v.slice(0, 45) + '…') : v;
  return el('table', { class: 'kv' },
    el('tbody', {}, rows.map(([k, v]) => el('tr', {}, el('th', { scope: 'row' }, k), el('td', {}, cell(v))))));
}

/** Flattens nested JSON into "a.b.c" rows; arrays of objects are summarised by length. */
function flatten(obj, prefix, out) {
  out = out || [];
  for (const [k, v] of Object.entries(obj || {})) {
    const key = prefix ? prefix + '.' + k : k;
    if (v && typeof v === 'object' && !Array.isArray(v)) flatten(v, key, out);
    else if (Array.isArray(v) && v.some((x) => x && typeof x === 'object')) out.push([key, v.length + ' entries']);
    else out.push([key, fmt(v)]);
  }
  return out;
}
function fmt(v) {
  if (typeof v === 'number') return Number.isInteger(v) ? String(v) : v.toPrecision(4).replace(/\.?0+$/, '');
  if (Array.isArray(v)) return v.map(fmt).join(', ');
  return String(v);
}
function stateBadge(state) {
  return el('span', { class: 'badge state-' + state, dataset: { state } }, state);
}
function when(ts) {
  if (!ts) return '';
  const d = new Date(ts);
  return isNaN(d) ? ts : d.toLocaleString();
}

// ---------- the API ----------

const TOKEN_KEY = 'rigd.token';

class ApiError extends Error {
  constructor(status, code, message) {
    super(message);
    this.status = status;
    this.code = code;
  }
}

async function errorOf(r) {
  try {
    const j = await r.json();
    if (j && j.error) return { code: j.error.code, message: j.error.message };
  } catch (_) { /* not JSON */ }
  return { code: 'http_' + r.status, message: r.status + ' ' + r.statusText };
}

/**
 * One request. Mutating requests carry the session's token; a 401 asks for a token once
 * and retries; every other refusal is an ApiError with the API's code and message.
 */
async function api(method, path, opts) {
  opts = opts || {};
  for (let attempt = 0; ; attempt++) {
    const headers = {};
    let body;
    if (opts.accept) headers.Accept = opts.accept;
    if (opts.json !== undefined) {
      headers['Content-Type'] = 'application/json';
      body = JSON.stringify(opts.json);
    } else if (opts.form) {
      body = opts.form;
    }
    const token = sessionStorage.getItem(TOKEN_KEY);
    const mutating = method !== 'GET' && method !== 'HEAD';
    if (token && mutating) headers.Authorization = 'Bearer ' + token;
    const r = await fetch(path, { method, headers, body });
    if (r.ok) return r;
    const e = await errorOf(r);
    if (r.status === 401 && mutating && attempt === 0) {
      const t = await askToken(token ? 'The rig refused the token: ' + e.message : 'This rig needs an access token to ' + (method === 'DELETE' ? 'delete' : 'start') + ' work.');
      if (t) continue;
      throw new ApiError(401, e.code, 'Refused: this rig needs an access token (' + e.message + ').');
    }
    if (r.status === 401) throw new ApiError(401, e.code, 'Refused: the access token was not accepted (' + e.message + ').');
    throw new ApiError(r.status, e.code, e.message + ' (' + r.status + ' ' + e.code + ')');
  }
}
async function getJson(path) {
  return (await api('GET', path)).json();
}

/** Asks for the token in a dialog; resolves to it (kept for this browser session) or null. */
function askToken(reason) {
  const dlg = $('#token-dialog');
  $('#token-reason').textContent = reason;
  const input = $('#token-input');
  input.value = '';
  return new Promise((resolve) => {
    const done = (value) => {
      dlg.removeEventListener('close', onClose);
      $('#token-cancel').removeEventListener('click', onCancel);
      if (dlg.open) dlg.close();
      if (value) sessionStorage.setItem(TOKEN_KEY, value);
      resolve(value || null);
    };
    const onClose = () => done(dlg.returnValue === 'ok' ? input.value.trim() : null);
    const onCancel = () => { dlg.returnValue = 'cancel'; dlg.close(); };
    dlg.addEventListener('close', onClose);
    $('#token-cancel').addEventListener('click', onCancel);
    dlg.returnValue = '';
    dlg.showModal();
    input.focus();
  });
}

/** Asks to confirm in a dialog (not window.confirm, which a tablet browser may suppress). */
function confirmDialog(text) {
  const dlg = $('#confirm-dialog');
  $('#confirm-text').textContent = text;
  return new Promise((resolve) => {
    dlg.addEventListener('close', () => resolve(dlg.returnValue === 'ok'), { once: true });
    dlg.returnValue = '';
    dlg.showModal();
    $('#confirm-cancel').focus();
  });
}

function showBanner(message) {
  const b = $('#banner');
  b.replaceChildren(el('span', { id: 'banner-text' }, message),
    el('button', { type: 'button', onclick: () => { b.hidden = true; } }, 'Dismiss'));
  b.hidden = false;
}
/** Runs an action; an error becomes the banner, never an uncaught rejection. */
async function guarded(fn) {
  try {
    return await fn();
  } catch (e) {
    showBanner(e.message || String(e));
    return undefined;
  }
}

// ---------- live events ----------

const listeners = new Set();
let source = null;
function openEvents() {
  source = new EventSource('/v1/events');
  for (const type of ['state', 'frame', 'deleted', 'lagged']) {
    source.addEventListener(type, (m) => {
      let data;
      try { data = JSON.parse(m.data); } catch (_) { return; }
      for (const f of listeners) f(data);
    });
  }
}
/** Calls f with every event until the returned function is called. */
function onEvent(f) {
  listeners.add(f);
  return () => listeners.delete(f);
}

// ---------- .npy files (float32/float64, C order) ----------

function parseNpy(buf) {
  const u8 = new Uint8Array(buf);
  if (u8[0] !== 0x93 || String.fromCharCode(...u8.subarray(1, 6)) !== 'NUMPY') throw new Error('not an .npy file');
  const major = u8[6];
  const dv = new DataView(buf);
  const hlen = major === 1 ? dv.getUint16(8, true) : dv.getUint32(8, true);
  const start = major === 1 ? 10 : 12;
  const header = new TextDecoder().decode(u8.subarray(start, start + hlen));
  const descr = (/'descr':\s*'([^']+)'/.exec(header) || [])[1];
  if (/'fortran_order':\s*True/.test(header)) throw new Error('Fortran-order .npy is not supported');
  const shape = ((/'shape':\s*\(([^)]*)\)/.exec(header) || [])[1] || '')
    .split(',').map((s) => s.trim()).filter(Boolean).map(Number);
  const n = shape.reduce((a, b) => a * b, 1);
  const off = start + hlen;
  let data;
  if (descr === '<f4') data = new Float32Array(buf.slice(off, off + 4 * n));
  else if (descr === '<f8') data = new Float64Array(buf.slice(off, off + 8 * n));
  else throw new Error('unsupported .npy type ' + descr);
  return { shape, data };
}
async function fetchNpy(url) {
  return parseNpy(await (await api('GET', url)).arrayBuffer());
}

// ---------- pages ----------

const pages = {};
let cleanup = [];

function route() {
  for (const f of cleanup) f();
  cleanup = [];
  const hash = location.hash.replace(/^#/, '') || '/';
  const main = $('#main');
  let page = 'rig';
  let run;
  let m;
  if (hash === '/' || hash === '') run = () => pages.rig(main);
  else if (hash === '/capture') { page = 'capture'; run = () => pages.capture(main); }
  else if (hash.startsWith('/captures/') && (m = /^\/captures\/([^/?]+)$/.exec(hash))) {
    page = 'captures';
    run = () => pages.one(main, decodeURIComponent(m[1]));
  } else if (hash.startsWith('/captures')) { page = 'captures'; run = () => pages.captures(main, hash); }
  else if (hash === '/reconstruct') { page = 'reconstruct'; run = () => pages.reconstruct(main); }
  else run = () => main.replaceChildren(el('h1', {}, 'No such page'), el('p', {}, el('a', { href: '#/' }, 'Back to the rig')));
  for (const a of document.querySelectorAll('nav a')) {
    if (a.dataset.page === page) a.setAttribute('aria-current', 'page');
    else a.removeAttribute('aria-current');
  }
  main.replaceChildren(el('p', { class: 'muted' }, 'Loading…'));
  document.body.dataset.page = page;
  delete document.body.dataset.ready;
  Promise.resolve(guarded(run)).then(() => { document.body.dataset.ready = page; });
}

// The rig: its parts, queue, storage, warnings and readiness, live.
pages.rig = async (main) => {
  const log = el('ol', { class: 'events', id: 'event-log', reversed: true });
  const body = el('div', { class: 'grid', id: 'rig-cards' });
  main.replaceChildren(el('h1', {}, 'Rig'), body,
    el('div', { class: 'card wide', style: 'margin-top:1rem' }, el('h2', {}, 'Events'), log));
  const draw = async () => {
    const [rig, ready] = await Promise.all([getJson('/v1/rig'), readiness()]);
    const part = (title, c) => el('div', { class: 'card' },
      el('h2', {}, title + ' ', el('span', { class: 'badge ' + (c.up ? 'ok' : 'bad') }, c.up ? 'up' : 'down')),
      kvTable([['driver', c.driver], ['description', c.description],
        ...Object.entries(c.details || {})]));
    const q = rig.queue || {};
    const s = rig.storage || {};
    body.replaceChildren(
      el('div', { class: 'card wide', id: 'rig-ready' },
        el('h2', {}, 'Readiness'),
        el('p', {}, el('span', { class: 'badge ' + (ready.ok ? 'ok' : 'bad') }, ready.ok ? 'ready' : 'not ready'), ' ', ready.message || ''),
        rig.simulated ? el('p', { class: 'muted' }, 'Simulated rig: captures carry ground truth.') : null,
        (rig.warnings || []).length ? el('ul', { class: 'error' }, rig.warnings.map((w) => el('li', {}, w))) : null),
      part('LED controller', rig.controller),
      part('Camera', rig.camera),
      part('Model', rig.model),
      el('div', { class: 'card', id: 'rig-queue' }, el('h2', {}, 'Queue'),
        kvTable([['state', q.state], ['queued', q.queued + ' of ' + q.queue_size], ['reconstructing', q.reconstructing]])),
      el('div', { class: 'card' }, el('h2', {}, 'Solvers and storage'),
        kvTable([['default solver', rig.default_solver], ['solvers', (rig.solvers || []).join(', ')],
          ['free', bytes(s.free_bytes)], ['reserve', bytes(s.reserve_bytes)], ['storage', s.ok ? 'ok' : 'full'],
          ['versions', Object.entries(rig.versions || {}).map(([k, v]) => k + ' ' + v).join(', ')]])));
  };
  await draw();
  let pending = null;
  cleanup.push(onEvent((e) => {
    log.prepend(el('li', {}, eventText(e)));
    while (log.children.length > 50) log.lastChild.remove();
    if (e.type !== 'frame' && !pending) {
      pending = setTimeout(() => { pending = null; guarded(draw); }, 300);
    }
  }));
  cleanup.push(() => clearTimeout(pending));
};

function eventText(e) {
  const t = new Date().toLocaleTimeString();
  if (e.type === 'state') return t + '  ' + e.id + '  ' + e.state;
  if (e.type === 'frame') return t + '  ' + e.id + '  frame ' + e.index + '/' + e.total + ' (LED ' + e.led + ')';
  if (e.type === 'deleted') return t + '  ' + e.id + '  deleted';
  if (e.type === 'lagged') return t + '  missed ' + e.missed + ' events';
  return t + '  ' + JSON.stringify(e);
}
function bytes(n) {
  if (typeof n !== 'number') return '';
  const u = ['B', 'KiB', 'MiB', 'GiB', 'TiB'];
  let i = 0;
  while (n >= 1024 && i < u.length - 1) { n /= 1024; i++; }
  return n.toFixed(i ? 1 : 0) + ' ' + u[i];
}

async function readiness() {
  const r = await fetch('/readyz');
  if (r.ok) return { ok: true, message: '' };
  const e = await errorOf(r);
  return { ok: false, message: e.message };
}
async function updateReadiness() {
  const b = $('#readiness');
  try {
    const r = await readiness();
    b.className = 'badge ' + (r.ok ? 'ok' : 'bad');
    b.textContent = r.ok ? 'ready' : 'not ready';
    b.title = r.message;
  } catch (_) {
    b.className = 'badge bad';
    b.textContent = 'unreachable';
    b.title = 'rigd does not answer';
  }
}

/** "1-4, 9" -> [1,2,3,4,9]; empty -> undefined (every LED). */
function parseLeds(text) {
  const t = text.trim();
  if (!t || t === 'all') return undefined;
  const out = [];
  for (const part of t.split(/[\s,]+/).filter(Boolean)) {
    const m = /^(\d+)(?:-(\d+))?$/.exec(part);
    if (!m) throw new Error('LEDs: "' + part + '" is not a number or a range such as 1-8');
    const a = Number(m[1]);
    const b = m[2] === undefined ? a : Number(m[2]);
    if (b < a) throw new Error('LEDs: the range ' + part + ' runs backwards');
    for (let k = a; k <= b; k++) out.push(k);
  }
  return out;
}

// Capture: the request form, then the capture's progress live.
pages.capture = async (main) => {
  const rig = await getJson('/v1/rig');
  const leds = Number((rig.controller.details || {}).leds) || 0;
  const solver = el('select', { id: 'cap-solver', name: 'solver' },
    el('option', { value: '' }, 'default (' + rig.default_solver + ')'),
    (rig.solvers || []).map((s) => el('option', { value: s }, s)));
  const form = el('form', { class: 'stack card', id: 'capture-form' },
    el('label', {}, 'LEDs (empty: all' + (leds ? ' ' + leds : '') + '; or e.g. 0-7, 12)',
      el('input', { id: 'cap-leds', name: 'leds', placeholder: 'all', autocomplete: 'off' })),
    el('label', {}, 'Exposure per frame (µs; empty: the rig\'s default)',
      el('input', { id: 'cap-exposure', name: 'exposure', type: 'number', min: 1, step: 1 })),
    el('label', {}, 'Tag (letters, digits, . _ -)',
      el('input', { id: 'cap-tag', name: 'tag', maxlength: 64, pattern: '[A-Za-z0-9._\\-]{1,64}', autocomplete: 'off' })),
    el('label', {}, 'Solver', solver),
    el('label', { class: 'check' }, el('input', { id: 'cap-reconstruct', type: 'checkbox', checked: true }), 'Reconstruct the normal map'),
    el('label', {}, 'Inspection outputs', el('select', { id: 'cap-inspect' },
      el('option', { value: '' }, 'the daemon\'s default'), el('option', { value: 'true' }, 'yes'), el('option', { value: 'false' }, 'no'))),
    el('div', { class: 'row' }, el('button', { class: 'primary', id: 'capture-button', type: 'submit' }, 'Capture')));
  const progress = el('section', { id: 'capture-progress' });
  main.replaceChildren(el('h1', {}, 'Capture'), form, progress);
  form.addEventListener('submit', (ev) => {
    ev.preventDefault();
    guarded(async () => {
      const req = {};
      const ledList = parseLeds($('#cap-leds').value);
      if (ledList) req.lights = ledList;
      const exp = $('#cap-exposure').value.trim();
      if (exp) req.exposure_us = Number(exp);
      const tag = $('#cap-tag').value.trim();
      if (tag) req.tag = tag;
      if (solver.value) req.solver = solver.value;
      req.reconstruct = $('#cap-reconstruct').checked;
      const insp = $('#cap-inspect').value;
      if (insp) req.inspect = insp === 'true';
      $('#capture-button').disabled = true;
      try {
        const meta = await (await api('POST', '/v1/captures', { json: req })).json();
        follow(progress, meta);
      } finally {
        $('#capture-button').disabled = false;
      }
    });
  });
};

const TERMINAL = new Set(['done', 'failed']);
const STORED = new Set(['captured', 'reconstructing', 'done', 'failed']);

/** Shows one capture's progress: state, a tile per frame as it arrives, then the frames. */
function follow(section, meta) {
  const id = meta.id;
  const state = el('span', { id: 'progress-state' }, stateBadge(meta.state));
  const bar = el('progress', { id: 'progress-bar', max: 1, value: 0 });
  const tiles = el('div', { class: 'thumbs', id: 'progress-tiles' });
  const frames = el('div', { class: 'thumbs', id: 'progress-frames' });
  const result = el('div', { id: 'progress-result' });
  section.replaceChildren(el('div', { class: 'card' },
    el('h2', {}, 'Capture ', el('a', { href: '#/captures/' + id, id: 'progress-link' }, id), ' ', state),
    bar, tiles, frames, result));
  const seen = new Map();
  let shown = false;
  let last = meta.state;
  const show = async (m) => {
    last = m.state;
    state.replaceChildren(stateBadge(m.state));
    if (STORED.has(m.state) && m.stack && !shown) {
      shown = true;
      bar.max = m.stack.frames; bar.value = m.stack.frames;
      frames.replaceChildren(...Array.from({ length: m.stack.frames }, (_, i) =>
        el('img', { src: '/v1/captures/' + id + '/frames/' + (i + 1) + '.png', alt: 'frame ' + (i + 1), title: 'frame ' + (i + 1), width: 72, height: 72 })));
      tiles.replaceChildren();
    }
    if (TERMINAL.has(m.state)) {
      stop();
      fill(result,
        timeline(m.timings),
        m.failure ? el('p', { class: 'error', id: 'progress-failure' }, 'Failed: ' + (m.failure.message || JSON.stringify(m.failure))) : null,
        m.links && m.links.normal_png ? el('figure', {}, el('img', { class: 'pic', src: m.links.normal_png, alt: 'normal map', id: 'progress-normal' }), el('figcaption', {}, 'Normal map')) : null,
        el('p', {}, el('a', { href: '#/captures/' + id }, 'Open the capture')));
    }
  };
  const off = onEvent((e) => {
    if (e.type === 'lagged') { guarded(refresh); return; }
    if (e.id !== id) return;
    if (e.type === 'frame' && !shown) {
      bar.max = e.total; bar.value = e.index;
      if (!seen.has(e.index)) {
        const t = el('div', { class: 'tile lit', title: 'frame ' + e.index + ', LED ' + e.led }, e.led === undefined ? e.index : 'LED ' + e.led);
        seen.set(e.index, t);
        tiles.append(t);
      }
    } else if (e.type === 'state' && e.state !== last) {
      guarded(refresh);
    }
  });
  // Events may be missed (the page loaded late, a proxy dropped the stream): poll as well.
  const refresh = async () => show(await getJson('/v1/captures/' + id));
  const timer = setInterval(() => guarded(refresh), 1000);
  const stop = () => { off(); clearInterval(timer); };
  cleanup.push(stop);
  guarded(refresh);
}

/** The capture's timeline: queue, capture, store, reconstruct, as one bar. */
function timeline(t) {
  t = t || {};
  const parts = [['queue', t.queue_ms], ['capture', t.capture_ms], ['store', t.store_ms], ['reconstruct', t.reconstruct_ms]]
    .filter(([, v]) => typeof v === 'number');
  const total = parts.reduce((a, [, v]) => a + v, 0);
  if (!total) return el('p', { class: 'muted' }, 'No timings yet.');
  return el('div', { class: 'timeline-box', id: 'timeline' },
    el('div', { class: 'timeline', role: 'img', 'aria-label': parts.map(([k, v]) => k + ' ' + v + ' ms').join(', ') },
      parts.map(([k, v]) => el('span', { class: 't-' + k, style: 'flex:' + Math.max(v, total / 200), title: k + ' ' + v + ' ms' }))),
    el('div', { class: 'legend' }, parts.map(([k, v]) => el('span', {}, el('i', { class: 't-' + k }), k + ' ' + v + ' ms'))));
}

// Captures: filters, a page of cards, paging, delete.
pages.captures = async (main, hash) => {
  const q = new URLSearchParams(hash.split('?')[1] || '');
  const filters = el('form', { class: 'filters', id: 'captures-filters' },
    el('label', {}, 'Tag', el('input', { name: 'tag', id: 'filter-tag', value: q.get('tag') || '', autocomplete: 'off' })),
    el('label', {}, 'State', el('select', { name: 'state', id: 'filter-state' },
      ['', 'queued', 'capturing', 'captured', 'reconstructing', 'done', 'failed'].map((s) =>
        el('option', { value: s, selected: (q.get('state') || '') === s }, s || 'any')))),
    el('label', {}, 'Since', el('input', { name: 'since', id: 'filter-since', type: 'date', value: q.get('since') || '' })),
    el('button', { type: 'submit' }, 'Filter'));
  filters.addEventListener('submit', (ev) => {
    ev.preventDefault();
    const p = new URLSearchParams();
    for (const k of ['tag', 'state', 'since']) {
      const v = filters.elements[k].value.trim();
      if (v) p.set(k, v);
    }
    location.hash = '#/captures' + (p.toString() ? '?' + p : '');
  });
  const list = el('div', { class: 'captures', id: 'captures-list' });
  const pager = el('div', { class: 'row', style: 'margin-top:1rem' });
  main.replaceChildren(el('h1', {}, 'Captures'), filters, list, pager);
  const cursors = [null];
  const load = async (cursor) => {
    const p = new URLSearchParams({ limit: '24' });
    if (q.get('tag')) p.set('tag', q.get('tag'));
    if (q.get('state')) p.set('state', q.get('state'));
    if (q.get('since')) p.set('since', new Date(q.get('since') + 'T00:00:00').toISOString());
    if (cursor) p.set('cursor', cursor);
    const page = await getJson('/v1/captures?' + p);
    list.replaceChildren(...page.items.map(card));
    if (!page.items.length) list.replaceChildren(el('p', { class: 'muted', id: 'captures-empty' }, 'No captures match.'));
    const depth = cursors.indexOf(cursor);
    pager.replaceChildren(
      el('button', { type: 'button', id: 'page-newer', disabled: depth <= 0, onclick: () => guarded(() => load(cursors[depth - 1])) }, '← Newer'),
      el('span', { class: 'muted' }, 'page ' + (depth + 1)),
      el('button', { type: 'button', id: 'page-older', disabled: !page.next, onclick: () => {
        if (!cursors.includes(page.next)) cursors.push(page.next);
        guarded(() => load(page.next));
      } }, 'Older →'));
  };
  const card = (c) => el('article', { class: 'capture-card', dataset: { id: c.id } },
    el('a', { class: 'open', href: '#/captures/' + c.id },
      c.links.normal_png ? el('img', { src: c.links.normal_png, alt: 'normal map of ' + c.id, loading: 'lazy' })
        : el('div', { class: 'noimg' }, c.state === 'done' ? 'no normal map' : c.state),
      el('div', { class: 'meta' }, el('div', {}, el('strong', {}, c.tag || c.id)),
        el('div', {}, stateBadge(c.state), ' ', el('span', { class: 'muted' }, when(c.timings && c.timings.created))))),
    el('div', { class: 'actions' }, el('button', { type: 'button', class: 'delete', onclick: () => del(c.id, () => load(cursors[cursors.length - 1])) }, 'Delete')));
  await load(null);
  const off = onEvent((e) => {
    if (e.type === 'state' && TERMINAL.has(e.state) || e.type === 'deleted') {
      const c = list.querySelector('[data-id="' + CSS.escape(e.id) + '"]');
      if (c || e.type === 'state') guarded(() => load(cursors[0]));
    }
  });
  cleanup.push(off);
};

async function del(id, after) {
  if (!(await confirmDialog('Delete capture ' + id + ' and all its files? This cannot be undone.'))) return;
  await guarded(async () => {
    await api('DELETE', '/v1/captures/' + encodeURIComponent(id));
    await after();
  });
}

// One capture: everything it has.
pages.one = async (main, id) => {
  const c = await getJson('/v1/captures/' + encodeURIComponent(id));
  const L = c.links || {};
  const head = el('div', { class: 'row' }, el('h1', { id: 'capture-title' }, c.tag ? c.tag + ' · ' + c.id : c.id), stateBadge(c.state));
  const summary = el('div', { class: 'card' }, el('h2', {}, 'Capture'),
    kvTable([['state', c.state], ['trigger', (c.trigger || {}).kind], ['created', when((c.timings || {}).created)],
      ['finished', when((c.timings || {}).finished)], ['request', JSON.stringify(c.request || {})],
      ['stack', c.stack ? c.stack.frames + ' frames, ' + c.stack.width + ' x ' + c.stack.height + (c.stack.dark ? ', dark frame' : '') : '—'],
      ...Object.entries(c.versions || {}).map(([k, v]) => ['version ' + k, v])]),
    timeline(c.timings),
    c.failure ? el('p', { class: 'error' }, 'Failed: ' + (c.failure.message || JSON.stringify(c.failure))) : null,
    el('div', { class: 'row' }, el('button', { type: 'button', class: 'danger', id: 'delete-capture', onclick: () => del(c.id, () => { location.hash = '#/captures'; }) }, 'Delete')));
  const quality = el('div', { class: 'card', id: 'quality' }, el('h2', {}, 'Quality report'),
    Object.keys(c.quality || {}).length ? kvTable(flatten(c.quality)) : el('p', { class: 'muted' }, 'None yet.'));
  const pics = el('div', { class: 'grid', id: 'pictures' });
  const figure = (src, caption, id) => el('figure', { class: 'card' }, el('img', { class: 'pic', src, alt: caption, id }), el('figcaption', {}, caption));
  if (L.normal_png) pics.append(figure(L.normal_png, 'Normal map', 'normal-map'));
  if (L.mask) pics.append(figure(L.mask, 'Mask', 'mask'));
  for (const [k, v] of Object.entries(L)) {
    if (k.endsWith('_png') && k !== 'normal_png') pics.append(figure(v, k.replace(/_png$/, '').replace(/_/g, ' '), 'pic-' + k));
  }
  const views = el('div', { class: 'grid', id: 'views' });
  const frames = el('div', { class: 'card wide', id: 'frames' });
  const downloads = el('div', { class: 'card wide', id: 'downloads' }, el('h2', {}, 'Files'),
    el('ul', { class: 'files' }, Object.entries(L).filter(([k, v]) => k !== 'self' && k !== 'frames' && !v.includes('{'))
      .map(([k, v]) => el('li', {}, el('a', { href: v, download: '' }, v.split('/').slice(4).join('/') || k)))));
  main.replaceChildren(head, el('div', { class: 'grid halves' }, summary, quality), el('h2', { style: 'margin-top:1rem' }, 'Pictures'), pics, views, frames, downloads);
  if (c.stack) drawFrames(frames, c);
  if (L.normal_npy) {
    const normals = await fetchNpy(L.normal_npy);
    views.append(relightView(normals));
    if (L.ground_truth) views.append(errorView(normals, await fetchNpy(L.ground_truth), c.quality && c.quality.ground_truth));
    if (L.depth_npy) {
      const model = L.rig_model ? await getJson(L.rig_model) : null;
      views.append(depthView(await fetchNpy(L.depth_npy), normals, model));
    }
  }
};

function drawFrames(box, c) {
  const base = '/v1/captures/' + c.id + '/frames/';
  const big = el('img', { class: 'pic', id: 'frame-large', alt: 'frame 1', src: base + '1.png' });
  const cap = el('figcaption', {}, 'Frame 1');
  const ks = Array.from({ length: c.stack.frames }, (_, i) => i + 1);
  if (c.stack.dark) ks.unshift(0);
  const strip = el('div', { class: 'thumbs', id: 'frame-strip', role: 'group', 'aria-label': 'Frames' });
  const pick = (k, b) => {
    big.src = base + k + '.png';
    big.alt = cap.textContent = k === 0 ? 'Dark frame' : 'Frame ' + k;
    for (const x of strip.children) x.setAttribute('aria-pressed', String(x === b));
  };
  for (const k of ks) {
    const b = el('button', { type: 'button', 'aria-pressed': String(k === 1), title: k === 0 ? 'dark frame' : 'frame ' + k },
      el('img', { src: base + k + '.png', alt: k === 0 ? 'dark frame' : 'frame ' + k, loading: 'lazy' }));
    b.addEventListener('click', () => pick(k, b));
    strip.append(b);
  }
  box.replaceChildren(el('h2', {}, 'Frames'), strip, el('figure', { style: 'margin-top:.6rem' }, big, cap));
}

/** Unit normals of an H x W x 3 map; null where the map is empty (outside the object). */
function unitAt(n, i) {
  const x = n[3 * i], y = n[3 * i + 1], z = n[3 * i + 2];
  const l = Math.hypot(x, y, z);
  return l > 0.5 ? [x / l, y / l, z / l] : null;
}

// Relighting: a virtual light dragged over the object (or moved with the arrow keys),
// shaded from the normals (Lambertian, uniform albedo).
function relightView(nmap) {
  const [h, w] = nmap.shape;
  const canvas = el('canvas', { class: 'view', id: 'relight', width: w, height: h, tabindex: 0,
    'aria-label': 'Relighting: drag or use the arrow keys to move the light' });
  const ctx = canvas.getContext('2d', { willReadFrequently: true });
  const img = ctx.createImageData(w, h);
  const light = { x: -0.4, y: 0.4 };
  const draw = () => {
    const r2 = light.x * light.x + light.y * light.y;
    const l = [light.x, light.y, Math.sqrt(Math.max(0, 1 - r2))];
    for (let i = 0; i < w * h; i++) {
      const n = unitAt(nmap.data, i);
      const p = 4 * i;
      if (!n) { img.data[p] = img.data[p + 1] = img.data[p + 2] = 0; img.data[p + 3] = 255; continue; }
      const s = Math.max(0, n[0] * l[0] + n[1] * l[1] + n[2] * l[2]);
      const v = Math.round(255 * Math.pow(0.04 + 0.9 * s, 1 / 2.2));
      img.data[p] = v; img.data[p + 1] = v; img.data[p + 2] = Math.min(255, v + 8); img.data[p + 3] = 255;
    }
    ctx.putImageData(img, 0, 0);
    canvas.dataset.light = light.x.toFixed(2) + ',' + light.y.toFixed(2);
    label.textContent = 'Light at x ' + light.x.toFixed(2) + ', y ' + light.y.toFixed(2) + ' (drag, or arrow keys)';
  };
  const set = (x, y) => {
    const r = Math.hypot(x, y);
    const k = r > 0.98 ? 0.98 / r : 1;
    light.x = x * k; light.y = y * k;
    draw();
  };
  const fromPointer = (e) => {
    const b = canvas.getBoundingClientRect();
    set(((e.clientX - b.left) / b.width) * 2 - 1, 1 - ((e.clientY - b.top) / b.height) * 2);
  };
  let dragging = false;
  canvas.addEventListener('pointerdown', (e) => { dragging = true; canvas.setPointerCapture(e.pointerId); fromPointer(e); });
  canvas.addEventListener('pointermove', (e) => { if (dragging) fromPointer(e); });
  canvas.addEventListener('pointerup', () => { dragging = false; });
  canvas.addEventListener('keydown', (e) => {
    const d = { ArrowLeft: [-0.1, 0], ArrowRight: [0.1, 0], ArrowUp: [0, 0.1], ArrowDown: [0, -0.1] }[e.key];
    if (!d) return;
    e.preventDefault();
    set(light.x + d[0], light.y + d[1]);
  });
  const label = el('figcaption', { id: 'relight-label' });
  draw();
  return el('figure', { class: 'card' }, el('h2', {}, 'Relight'), canvas, label);
}

/** A colour for an angular error: blue (0) through green and yellow to red (30 deg and more). */
function errColour(deg) {
  const t = Math.min(1, deg / 30);
  const stops = [[49, 54, 149], [69, 117, 180], [116, 173, 209], [254, 224, 144], [244, 109, 67], [165, 0, 38]];
  const f = t * (stops.length - 1);
  const i = Math.min(stops.length - 2, Math.floor(f));
  const u = f - i;
  return stops[i].map((a, j) => Math.round(a + (stops[i + 1][j] - a) * u));
}

// The angular error against the ground truth, per pixel, with its mean and median.
function errorView(nmap, gt, reported) {
  const [h, w] = nmap.shape;
  const canvas = el('canvas', { class: 'view', id: 'error-map', width: w, height: h, role: 'img' });
  const ctx = canvas.getContext('2d', { willReadFrequently: true });
  const img = ctx.createImageData(w, h);
  const errs = [];
  for (let i = 0; i < w * h; i++) {
    const a = unitAt(nmap.data, i);
    const b = unitAt(gt.data, i);
    const p = 4 * i;
    img.data[p + 3] = 255;
    if (!a || !b) continue;
    const d = Math.acos(Math.max(-1, Math.min(1, a[0] * b[0] + a[1] * b[1] + a[2] * b[2]))) * 180 / Math.PI;
    errs.push(d);
    const col = errColour(d);
    img.data[p] = col[0]; img.data[p + 1] = col[1]; img.data[p + 2] = col[2];
  }
  ctx.putImageData(img, 0, 0);
  const mean = errs.reduce((s, x) => s + x, 0) / Math.max(1, errs.length);
  const sorted = errs.slice().sort((x, y) => x - y);
  const median = sorted.length ? (sorted.length % 2 ? sorted[(sorted.length - 1) / 2] : (sorted[sorted.length / 2 - 1] + sorted[sorted.length / 2]) / 2) : 0;
  canvas.dataset.mean = mean.toFixed(4);
  canvas.dataset.pixels = String(errs.length);
  canvas.setAttribute('aria-label', 'Angular error map, mean ' + mean.toFixed(2) + ' degrees');
  const scale = el('div', { class: 'legend' }, [0, 10, 20, 30].map((d) => {
    const c = errColour(d);
    return el('span', {}, el('i', { style: 'background:rgb(' + c.join(',') + ')' }), d + (d === 30 ? '°+' : '°'));
  }));
  return el('figure', { class: 'card' }, el('h2', {}, 'Error against the ground truth'), canvas, scale,
    el('figcaption', { id: 'error-stats' }, 'mean ' + mean.toFixed(2) + '°, median ' + median.toFixed(2) + '° over ' + errs.length + ' pixels' +
      (reported && typeof reported.mean_deg === 'number' ? ' (the daemon reported ' + reported.mean_deg.toFixed(2) + '°)' : '')));
}

// Depth as a point cloud in 3D, orbited by dragging (or the arrow keys), zoomed by the wheel.
function depthView(depth, nmap, model) {
  const [h, w] = depth.shape;
  const cam = model && model.camera;
  const pts = [];
  const step = Math.max(1, Math.ceil(Math.sqrt((w * h) / 90000)));
  for (let r = 0; r < h; r += step) {
    for (let c = 0; c < w; c += step) {
      const i = r * w + c;
      const d = depth.data[i];
      if (!(d > 0) || !Number.isFinite(d)) continue;
      let x, y;
      if (cam && cam.model === 'pinhole') { x = (c + 0.5 - cam.cx) / cam.fx * d; y = -(r + 0.5 - cam.cy) / cam.fy * d; }
      else { const s = cam && cam.mm_per_pixel ? cam.mm_per_pixel : 1; x = (c + 0.5 - w / 2) * s; y = -(r + 0.5 - h / 2) * s; }
      pts.push([x, y, -d, unitAt(nmap.data, i) || [0, 0, 1]]);
    }
  }
  const size = 420;
  const canvas = el('canvas', { class: 'view', id: 'depth-view', width: size, height: size, tabindex: 0,
    'aria-label': '3D view of the depth: drag or use the arrow keys to turn it' });
  const caption = el('figcaption', {}, pts.length + ' points' + (cam ? ', millimetres' : ', pixel units'));
  const box = el('figure', { class: 'card' }, el('h2', {}, 'Depth in 3D'), canvas, caption);
  if (!pts.length) { caption.textContent = 'The depth map is empty.'; return box; }
  // Each point is drawn as a square as wide as its pixel's footprint, so the surface closes.
  const spacing = step * (cam && cam.model === 'pinhole' ? (pts[0] ? -pts[0][2] : 1) / cam.fx : (cam && cam.mm_per_pixel) || 1);
  const centre = [0, 1, 2].map((k) => pts.reduce((s, p) => s + p[k], 0) / pts.length);
  const radius = Math.max(...pts.map((p) => Math.hypot(p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]))) || 1;
  const view = { yaw: 0.5, pitch: 0.6, zoom: 1 };
  const ctx = canvas.getContext('2d', { willReadFrequently: true });
  const img = ctx.createImageData(size, size);
  const zbuf = new Float32Array(size * size);
  const draw = () => {
    img.data.fill(0);
    for (let i = 3; i < img.data.length; i += 4) img.data[i] = 255;
    zbuf.fill(-Infinity);
    const cy = Math.cos(view.yaw), sy = Math.sin(view.yaw), cp = Math.cos(view.pitch), sp = Math.sin(view.pitch);
    const k = (size * 0.45 * view.zoom) / radius;
    const spot = Math.max(2, Math.min(12, Math.ceil(k * spacing * 1.3)));
    for (const [px, py, pz, n] of pts) {
      const x0 = px - centre[0], y0 = py - centre[1], z0 = pz - centre[2];
      // Turn about y (yaw), then about x (pitch): the camera looks down -z of the view.
      const x1 = cy * x0 + sy * z0, z1 = -sy * x0 + cy * z0;
      const y2 = cp * y0 - sp * z1, z2 = sp * y0 + cp * z1;
      const nx = cy * n[0] + sy * n[2], nz1 = -sy * n[0] + cy * n[2];
      const ny = cp * n[1] - sp * nz1, nz = sp * n[1] + cp * nz1;
      const shade = Math.max(0, 0.35 * nx + 0.45 * ny + 0.82 * nz);
      const v = Math.round(255 * Math.pow(0.08 + 0.9 * shade, 1 / 2.2));
      const sx = Math.round(size / 2 + x1 * k - spot / 2), syy = Math.round(size / 2 - y2 * k - spot / 2);
      for (let dy = 0; dy < spot; dy++) {
        for (let dx = 0; dx < spot; dx++) {
          const X = sx + dx, Y = syy + dy;
          if (X < 0 || Y < 0 || X >= size || Y >= size) continue;
          const j = Y * size + X;
          if (z2 <= zbuf[j]) continue;
          zbuf[j] = z2;
          img.data[4 * j] = v; img.data[4 * j + 1] = Math.round(v * 0.93); img.data[4 * j + 2] = Math.round(v * 0.85);
        }
      }
    }
    ctx.putImageData(img, 0, 0);
    canvas.dataset.view = view.yaw.toFixed(2) + ',' + view.pitch.toFixed(2);
  };
  let last = null;
  canvas.addEventListener('pointerdown', (e) => { last = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
  canvas.addEventListener('pointermove', (e) => {
    if (!last) return;
    view.yaw += (e.clientX - last[0]) * 0.01;
    view.pitch = Math.max(-1.5, Math.min(1.5, view.pitch + (e.clientY - last[1]) * 0.01));
    last = [e.clientX, e.clientY];
    draw();
  });
  canvas.addEventListener('pointerup', () => { last = null; });
  canvas.addEventListener('wheel', (e) => { e.preventDefault(); view.zoom = Math.max(0.3, Math.min(6, view.zoom * Math.exp(-e.deltaY * 0.001))); draw(); }, { passive: false });
  canvas.addEventListener('keydown', (e) => {
    const d = { ArrowLeft: [-0.15, 0], ArrowRight: [0.15, 0], ArrowUp: [0, -0.15], ArrowDown: [0, 0.15] }[e.key];
    if (!d) return;
    e.preventDefault();
    view.yaw += d[0];
    view.pitch = Math.max(-1.5, Math.min(1.5, view.pitch + d[1]));
    draw();
  });
  draw();
  return box;
}

// Reconstruct: a DiLiGenT folder (or its files) dropped or chosen, uploaded, solved, kept.
pages.reconstruct = async (main) => {
  const rig = await getJson('/v1/rig');
  let files = [];
  let order = null;
  const summary = el('div', { id: 'upload-summary', class: 'muted' }, 'No files chosen.');
  const pickFiles = el('input', { type: 'file', id: 'upload-files', multiple: true, accept: '.png,.txt' });
  const pickDir = el('input', { type: 'file', id: 'upload-folder', webkitdirectory: true, multiple: true });
  const take = async (list) => {
    files = Array.from(list);
    const names = files.find((f) => f.name.toLowerCase() === 'filenames.txt');
    order = names ? (await names.text()).split(/\r?\n/).map((s) => s.trim()).filter(Boolean) : null;
    summarise();
  };
  pickFiles.addEventListener('change', () => guarded(() => take(pickFiles.files)));
  pickDir.addEventListener('change', () => guarded(() => take(pickDir.files)));
  const drop = el('div', { class: 'drop', id: 'upload-drop' }, 'Drop a DiLiGenT folder or its files here');
  drop.addEventListener('dragover', (e) => { e.preventDefault(); drop.classList.add('over'); });
  drop.addEventListener('dragleave', () => drop.classList.remove('over'));
  drop.addEventListener('drop', (e) => {
    e.preventDefault();
    drop.classList.remove('over');
    guarded(async () => take(await droppedFiles(e.dataTransfer)));
  });
  const solver = el('select', { id: 'upload-solver' },
    el('option', { value: '' }, 'default (' + rig.default_solver + ')'),
    (rig.solvers || []).map((s) => el('option', { value: s }, s)));
  const tag = el('input', { id: 'upload-tag', maxlength: 64, autocomplete: 'off' });
  const go = el('button', { type: 'submit', class: 'primary', id: 'upload-button' }, 'Reconstruct');
  const status = el('p', { id: 'upload-status', role: 'status' });
  const form = el('form', { class: 'stack card', id: 'upload-form' },
    el('label', {}, 'Files', pickFiles), el('label', {}, 'Or a folder', pickDir), drop, summary,
    el('label', {}, 'Solver', solver), el('label', {}, 'Tag of the kept capture (optional)', tag),
    el('div', { class: 'row' }, go), status);
  main.replaceChildren(el('h1', {}, 'Reconstruct'),
    el('p', { class: 'muted' }, 'Upload a photometric-stereo stack in the DiLiGenT layout (frames, light_directions.txt, light_intensities.txt, optionally filenames.txt, mask.png, dark.png). The daemon solves it and keeps it as a capture.'),
    form);
  function summarise() {
    try {
      const s = classify(files, order);
      summary.className = '';
      summary.replaceChildren(s.frames.length + ' frames; ' +
        ['light_directions.txt', 'light_intensities.txt', 'filenames.txt', 'mask.png', 'dark.png']
          .map((n) => n + (s.parts[n] ? ' ✓' : ' –')).join(', '));
    } catch (e) {
      summary.className = 'error';
      summary.textContent = e.message;
    }
  }
  form.addEventListener('submit', (ev) => {
    ev.preventDefault();
    guarded(async () => {
      const s = classify(files, order);
      const fd = new FormData();
      for (const f of s.frames) fd.append('frames', f, f.name);
      for (const [n, f] of Object.entries(s.parts)) fd.append(n, f, n);
      if (solver.value) fd.append('solver', solver.value);
      if (tag.value.trim()) fd.append('tag', tag.value.trim());
      go.disabled = true;
      status.textContent = 'Uploading ' + s.frames.length + ' frames and reconstructing…';
      try {
        const c = await (await api('POST', '/v1/reconstructions?format=json', { form: fd, accept: 'application/json' })).json();
        status.textContent = 'Done: capture ' + c.id;
        location.hash = '#/captures/' + c.id;
      } catch (e) {
        status.textContent = '';
        throw e;
      } finally {
        go.disabled = false;
      }
    });
  });
};

const PARTS = ['light_directions.txt', 'light_intensities.txt', 'filenames.txt', 'mask.png', 'dark.png'];
// A capture folder's own outputs: never frames (the API refuses them as frame names).
const OUTPUTS = ['normal.png', 'error.png', 'relight.png', 'albedo.png', 'curvature.png', 'defects.png'];

/** Sorts a DiLiGenT folder's files into the upload's parts and its frames, in order. */
function classify(list, order) {
  if (!list.length) throw new Error('Choose a folder or its files first.');
  const parts = {};
  const pngs = [];
  for (const f of list) {
    const n = f.name.toLowerCase();
    if (PARTS.includes(n)) parts[n] = f;
    else if (n.endsWith('.png') && !n.startsWith('normal_gt') && !OUTPUTS.includes(n)) pngs.push(f);
  }
  for (const need of ['light_directions.txt', 'light_intensities.txt']) {
    if (!parts[need]) throw new Error('The folder has no ' + need + '.');
  }
  const byName = new Map(pngs.map((f) => [f.name, f]));
  let frames;
  if (order) {
    frames = order.map((n) => {
      const f = byName.get(n);
      if (!f) throw new Error('filenames.txt names ' + n + ', which is not among the files.');
      return f;
    });
  } else {
    frames = pngs.sort((a, b) => a.name.localeCompare(b.name, undefined, { numeric: true }));
  }
  if (!frames.length) throw new Error('The folder has no frames (PNG files).');
  return { parts, frames };
}

/** The files of a drop, walking into dropped folders. */
async function droppedFiles(dt) {
  const out = [];
  const walk = async (entry) => {
    if (entry.isFile) out.push(await new Promise((res, rej) => entry.file(res, rej)));
    else if (entry.isDirectory) {
      const reader = entry.createReader();
      for (;;) {
        const batch = await new Promise((res, rej) => reader.readEntries(res, rej));
        if (!batch.length) break;
        for (const e of batch) await walk(e);
      }
    }
  };
  const entries = Array.from(dt.items || []).map((i) => i.webkitGetAsEntry && i.webkitGetAsEntry()).filter(Boolean);
  if (entries.length) for (const e of entries) await walk(e);
  else out.push(...Array.from(dt.files || []));
  return out;
}

// ---------- start ----------

window.addEventListener('hashchange', route);
openEvents();
updateReadiness();
setInterval(updateReadiness, 5000);
route();
