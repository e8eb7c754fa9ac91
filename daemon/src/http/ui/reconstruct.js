// The reconstruct page (#/reconstruct): a DiLiGenT folder uploaded, solved and kept.
import { el } from './dom.js';
import { api, getJson, guarded } from './api.js';
import { solverSelect } from './capture.js';

export async function reconstructPage(main) {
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
  const solver = solverSelect(rig, 'upload-solver');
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
