// Loaded before anything else: records every script error, rejected promise, failed
// resource and Content-Security-Policy violation, so that the page can show them and the
// browser tests can assert there were none.
'use strict';
window.rigErrors = [];
window.addEventListener('error', (e) => {
  const t = e.target;
  const what = t && t !== window && (t.src || t.href)
    ? 'failed to load ' + (t.src || t.href)
    : (e.message || 'error') + (e.filename ? ' at ' + e.filename + ':' + e.lineno : '');
  window.rigErrors.push(what);
}, true);
window.addEventListener('unhandledrejection', (e) => {
  window.rigErrors.push('unhandled rejection: ' + (e.reason && e.reason.message || e.reason));
});
window.addEventListener('securitypolicyviolation', (e) => {
  window.rigErrors.push('blocked by the content security policy: ' + e.violatedDirective + ' ' + e.blockedURI);
});
