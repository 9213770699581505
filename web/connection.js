// The connection: the top bar's connection state, the "disconnected —
// reconnecting…" banner (saying whether the server answers HTTP at all: if
// it does, the token is the likely cause), the page's stale look while no
// live data arrives, and the token form (kept in sessionStorage by link.js;
// saving it reconnects).
import { getToken, setToken } from './link.js';
import { $, setText } from './dom.js';

/**
 * Wires the token form. `link` is the live link, `log(text, kind)` writes to
 * the command log, `health()` reads `GET /api/health` (resolves to its
 * status, null when not reachable), `onChange()` is called on every change
 * of the link's state. Returns `onStatus(status)`, the link's callback.
 */
export function initConnection({ link, log, health, onChange }) {
  function onStatus({ state, retryInMs, detail }) {
    const el = $('conn-status');
    el.dataset.state = state;
    const text = {
      connecting: 'connecting…',
      open: 'live',
      stalled: 'connected, no data for 3 s',
      closed: `disconnected, retry in ${((retryInMs || 0) / 1000).toFixed(1)} s`,
    }[state];
    setText('conn-text', text);
    const down = state === 'closed' || (state === 'connecting' && link.attempt > 0);
    $('banner').hidden = !down;
    document.body.classList.toggle('stale', state !== 'open');
    onChange();
    if (state === 'closed') {
      // tell apart "server down" from "server up but the socket refused (token?)"
      health().then((st) => {
        if (link.state === 'open') return;
        setText(
          'banner-detail',
          st === 200
            ? 'The server answers but refused the live connection; if it was started with --token, check the bearer token below.'
            : `Server not reachable (${detail || 'no answer'}).`,
        );
      });
    }
    if (state === 'open') setText('banner-detail', '');
  }

  $('token').value = getToken();
  $('token-form').addEventListener('submit', (ev) => {
    ev.preventDefault();
    setToken($('token').value.trim());
    log(getToken() ? 'Token saved for this tab; reconnecting.' : 'Token cleared; reconnecting.', 'info');
    link.reconnect();
  });

  return { onStatus };
}
