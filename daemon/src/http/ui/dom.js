// DOM helpers: elements built from data (never HTML strings), tables, formats.


/** Builds an element; attributes starting with "on" are listeners; text is never HTML. */
export function el(tag, attrs, ...children) {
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
export const $ = (sel, root) => (root || document).querySelector(sel);
/** Replaces a node's children, leaving out the null and false of conditional parts. */
export function fill(node, ...kids) {
  node.replaceChildren(...kids.flat().filter((k) => k !== null && k !== undefined && k !== false));
}

export function kvTable(rows) {
  // Long values (hashes, paths) are cut, whole in the tooltip.
  const cell = (v) => typeof v === 'string' && v.length > 48 ? el('span', { title: v }, v.slice(0, 45) + '…') : v;
  return el('table', { class: 'kv' },
    el('tbody', {}, rows.map(([k, v]) => el('tr', {}, el('th', { scope: 'row' }, k), el('td', {}, cell(v))))));
}

/** Flattens nested JSON into "a.b.c" rows; arrays of objects are summarised by length. */
export function flatten(obj, prefix, out) {
  out = out || [];
  for (const [k, v] of Object.entries(obj || {})) {
    const key = prefix ? prefix + '.' + k : k;
    if (v && typeof v === 'object' && !Array.isArray(v)) flatten(v, key, out);
    else if (Array.isArray(v) && v.some((x) => x && typeof x === 'object')) out.push([key, v.length + ' entries']);
    else out.push([key, fmt(v)]);
  }
  return out;
}
export function fmt(v) {
  if (typeof v === 'number') return Number.isInteger(v) ? String(v) : v.toPrecision(4).replace(/\.?0+$/, '');
  if (Array.isArray(v)) return v.map(fmt).join(', ');
  return String(v);
}
export function stateBadge(state) {
  return el('span', { class: 'badge state-' + state, dataset: { state } }, state);
}
export function when(ts) {
  if (!ts) return '';
  const d = new Date(ts);
  return isNaN(d) ? ts : d.toLocaleString();
}

export function bytes(n) {
  if (typeof n !== 'number') return '';
  const u = ['B', 'KiB', 'MiB', 'GiB', 'TiB'];
  let i = 0;
  while (n >= 1024 && i < u.length - 1) { n /= 1024; i++; }
  return n.toFixed(i ? 1 : 0) + ' ' + u[i];
}
