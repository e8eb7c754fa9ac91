// The capture page (#/capture): the request form, then the capture followed live.
import { $, el, fill, stateBadge } from './dom.js';
import { api, getJson, guarded, onEvent, onLeave } from './api.js';

/** A choice of the rig's solvers; the empty value is the daemon's default. */
export function solverSelect(rig, id) {
  return el('select', { id, name: 'solver' },
    el('option', { value: '' }, 'default (' + rig.default_solver + ')'),
    (rig.solvers || []).map((s) => el('option', { value: s }, s)));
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
export async function capturePage(main) {
  const rig = await getJson('/v1/rig');
  const leds = Number((rig.controller.details || {}).leds) || 0;
  const solver = solverSelect(rig, 'cap-solver');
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

export const TERMINAL = new Set(['done', 'failed']);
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
        failure(m, 'progress-failure'),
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
  onLeave(stop);
  guarded(refresh);
}

/** A failed capture's `error` ({kind, message}), or null. */
export function failure(meta, id) {
  const e = meta.error;
  return e ? el('p', { class: 'error', id }, 'Failed (' + e.kind + '): ' + e.message) : null;
}

/** The capture's timeline: queue, capture, store, reconstruct, as one bar. */
export function timeline(t) {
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
