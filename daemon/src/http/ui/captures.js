// The captures (#/captures) and one capture (#/captures/{id}) with everything it has.
import { el, flatten, kvTable, stateBadge, when } from './dom.js';
import { api, confirmDialog, fetchNpy, getJson, guarded, onEvent, onLeave } from './api.js';
import { TERMINAL, failure, timeline } from './capture.js';
import { depthView, errorView, relightView } from './views.js';

export async function capturesPage(main, hash) {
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
  let current = null;
  const load = async (cursor) => {
    current = cursor;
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
    el('div', { class: 'actions' }, el('button', { type: 'button', class: 'delete', onclick: () => del(c.id, () => load(current)) }, 'Delete')));
  await load(null);
  // Live: a capture that ends appears on the first page; one shown here that changes or
  // goes is redrawn in place. Other pages are left still, so paging stays where it is.
  const off = onEvent((e) => {
    if (e.type === 'lagged') { guarded(() => load(current)); return; }
    const shownHere = e.id && list.querySelector('[data-id="' + CSS.escape(e.id) + '"]');
    const ended = e.type === 'state' && (TERMINAL.has(e.state) || e.state === 'queued');
    if (shownHere || (ended && current === null)) guarded(() => load(current));
  });
  onLeave(off);
};

async function del(id, after) {
  if (!(await confirmDialog('Delete capture ' + id + ' and all its files? This cannot be undone.'))) return;
  await guarded(async () => {
    await api('DELETE', '/v1/captures/' + encodeURIComponent(id));
    await after();
  });
}

// One capture: everything it has.
export async function onePage(main, id) {
  const c = await getJson('/v1/captures/' + encodeURIComponent(id));
  const L = c.links || {};
  const head = el('div', { class: 'row' }, el('h1', { id: 'capture-title' }, c.tag ? c.tag + ' · ' + c.id : c.id), stateBadge(c.state));
  const summary = el('div', { class: 'card' }, el('h2', {}, 'Capture'),
    kvTable([['state', c.state], ['trigger', (c.trigger || {}).kind], ['created', when((c.timings || {}).created)],
      ['finished', when((c.timings || {}).finished)], ['request', JSON.stringify(c.request || {})],
      ['stack', c.stack ? c.stack.frames + ' frames, ' + c.stack.width + ' x ' + c.stack.height + (c.stack.dark ? ', dark frame' : '') : '—'],
      ...Object.entries(c.versions || {}).map(([k, v]) => ['version ' + k, v])]),
    timeline(c.timings),
    failure(c, 'capture-failure'),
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
