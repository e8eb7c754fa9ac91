// The rig page (#/): its parts, queue, storage, warnings and readiness, live.
import { $, bytes, el, kvTable } from './dom.js';
import { errorOf, getJson, guarded, onEvent, onLeave } from './api.js';

export async function rigPage(main) {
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
  onLeave(onEvent((e) => {
    log.prepend(el('li', {}, eventText(e)));
    while (log.children.length > 50) log.lastChild.remove();
    if (e.type !== 'frame' && !pending) {
      pending = setTimeout(() => { pending = null; guarded(draw); }, 300);
    }
  }));
  onLeave(() => clearTimeout(pending));
};

function eventText(e) {
  const t = new Date().toLocaleTimeString();
  if (e.type === 'state') return t + '  ' + e.id + '  ' + e.state;
  if (e.type === 'frame') return t + '  ' + e.id + '  frame ' + e.index + '/' + e.total + ' (LED ' + e.led + ')';
  if (e.type === 'deleted') return t + '  ' + e.id + '  deleted';
  if (e.type === 'lagged') return t + '  missed ' + e.missed + ' events';
  return t + '  ' + JSON.stringify(e);
}
async function readiness() {
  const r = await fetch('/readyz');
  if (r.ok) return { ok: true, message: '' };
  const e = await errorOf(r);
  return { ok: false, message: e.message };
}
export async function updateReadiness() {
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
