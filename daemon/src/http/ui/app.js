// rigd's viewer: a single page over the HTTP API (/v1), no framework, no build step.
// Pages (hash routes): #/ rig, #/capture, #/captures, #/captures/{id}, #/reconstruct.
// The page never weakens the API: it sends the bearer token only with mutating requests
// (reads carry it as a same-site cookie, which only a rig with protect_reads looks at),
// asks for it once per browser session when the API answers 401, and shows every refusal.
import { $, el } from './dom.js';
import { guarded, leave, openEvents } from './api.js';
import { capturePage } from './capture.js';
import { capturesPage, onePage } from './captures.js';
import { reconstructPage } from './reconstruct.js';
import { rigPage, updateReadiness } from './rig.js';

function route() {
  leave();
  const hash = location.hash.replace(/^#/, '') || '/';
  const main = $('#main');
  let page = 'rig';
  let run;
  let m;
  if (hash === '/' || hash === '') run = () => rigPage(main);
  else if (hash === '/capture') { page = 'capture'; run = () => capturePage(main); }
  else if (hash.startsWith('/captures/') && (m = /^\/captures\/([^/?]+)$/.exec(hash))) {
    page = 'captures';
    run = () => onePage(main, decodeURIComponent(m[1]));
  } else if (hash.startsWith('/captures')) { page = 'captures'; run = () => capturesPage(main, hash); }
  else if (hash === '/reconstruct') { page = 'reconstruct'; run = () => reconstructPage(main); }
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

window.addEventListener('hashchange', route);
openEvents();
updateReadiness();
setInterval(updateReadiness, 5000);
route();
