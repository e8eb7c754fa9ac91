// The API (/v1) as the page uses it: requests with the session's token, refusals as errors,
// the token and confirmation dialogs, the live event stream, .npy files.
import { $, el } from './dom.js';


const TOKEN_KEY = 'rigd.token';

export class ApiError extends Error {
  constructor(status, code, message) {
    super(message);
    this.status = status;
    this.code = code;
  }
}

export async function errorOf(r) {
  try {
    const j = await r.json();
    if (j && j.error) return { code: j.error.code, message: j.error.message };
  } catch (_) { /* not JSON */ }
  return { code: 'http_' + r.status, message: r.status + ' ' + r.statusText };
}

/**
 * One request. Mutating requests carry the session's token (reads carry its cookie, for a
 * rig that protects them); a 401 asks for a token once and retries; every other refusal
 * is an ApiError with the API's code and message.
 */
export async function api(method, path, opts) {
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
    if (r.status === 401 && attempt === 0) {
      const what = !mutating ? 'show its captures' : method === 'DELETE' ? 'delete' : 'start work';
      const t = await askToken(token ? 'The rig refused the token: ' + e.message : 'This rig needs an access token to ' + what + '.');
      if (t) continue;
      throw new ApiError(401, e.code, 'Refused: this rig needs an access token (' + e.message + ').');
    }
    if (r.status === 401) throw new ApiError(401, e.code, 'Refused: the access token was not accepted (' + e.message + ').');
    throw new ApiError(r.status, e.code, e.message + ' (' + r.status + ' ' + e.code + ')');
  }
}
export async function getJson(path) {
  return (await api('GET', path)).json();
}

/** Asks for the token in a dialog; resolves to it (kept for this browser session) or null. */
export function askToken(reason) {
  const dlg = $('#token-dialog');
  $('#token-reason').textContent = reason;
  const input = $('#token-input');
  input.value = '';
  return new Promise((resolve) => {
    const done = (value) => {
      dlg.removeEventListener('close', onClose);
      $('#token-cancel').removeEventListener('click', onCancel);
      if (dlg.open) dlg.close();
      if (value) {
        sessionStorage.setItem(TOKEN_KEY, value);
        // For what cannot send a header (images, the event stream) when reads are
        // protected; the API never takes it for a change.
        document.cookie = 'rigd_token=' + encodeURIComponent(value) + '; path=/; SameSite=Strict';
        if (source && source.readyState === EventSource.CLOSED) openEvents();
      }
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
export function confirmDialog(text) {
  const dlg = $('#confirm-dialog');
  $('#confirm-text').textContent = text;
  return new Promise((resolve) => {
    dlg.addEventListener('close', () => resolve(dlg.returnValue === 'ok'), { once: true });
    dlg.returnValue = '';
    dlg.showModal();
    $('#confirm-cancel').focus();
  });
}

export function showBanner(message) {
  const b = $('#banner');
  b.replaceChildren(el('span', { id: 'banner-text' }, message),
    el('button', { type: 'button', onclick: () => { b.hidden = true; } }, 'Dismiss'));
  b.hidden = false;
}
/** Runs an action; an error becomes the banner, never an uncaught rejection. */
export async function guarded(fn) {
  try {
    return await fn();
  } catch (e) {
    showBanner(e.message || String(e));
    return undefined;
  }
}

// ---------- live events and the page's lifetime ----------

const listeners = new Set();
let source = null;
export function openEvents() {
  source = new EventSource('/v1/events');
  for (const type of ['state', 'frame', 'deleted', 'lagged']) {
    source.addEventListener(type, (m) => {
      let data;
      try { data = JSON.parse(m.data); } catch (_) { return; }
      for (const f of listeners) f(data);
    });
  }
}
/** What the shown page undoes when another is shown (listeners, timers). */
const leaving = [];
/** Runs f when the page changes. */
export function onLeave(f) {
  leaving.push(f);
}
/** Undoes the shown page's listeners and timers (the router, before it draws another). */
export function leave() {
  for (const f of leaving.splice(0)) f();
}

/** Calls f with every event until the returned function is called. */
export function onEvent(f) {
  listeners.add(f);
  return () => listeners.delete(f);
}

// ---------- .npy files (float32/float64, C order) ----------

export function parseNpy(buf) {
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
export async function fetchNpy(url) {
  return parseNpy(await (await api('GET', url)).arrayBuffer());
}
