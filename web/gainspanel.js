// The gains panel: the form built from `GET /api/gains` (gains.js), Apply,
// Revert, Reload, the damping switch and, through gainscompare.js, "Preview
// change".
//
// Only the edited fields are sent, as a `gains` patch over the link; the
// server's validation message appears under the form. The damping switch
// sends `{"damping": {"enabled": …}}` at once, keeping any edits. The
// controller is a select of the choices `GET /api/health` lists.
import { rest, errorMessage } from './link.js';
import { GainsForm } from './gains.js';
import { $, setText, showFormError, formBody } from './dom.js';
import { initGainsCompare } from './gainscompare.js';

/**
 * Wires the panel. `link` sends the patches, `log(text, kind)` writes to the
 * command log, `state()` is the latest state frame, `setInfo(text)` shows the
 * controller in use in the footer. Returns `onOpen()` (after each
 * (re)connection: reloads the gains unless edited) and
 * `setControllers(names)` (the controller choices).
 */
export function initGains({ link, log, state, setInfo }) {
  let inUse = null; // the gains in use, as last read or answered
  const form = new GainsForm($('gains-fields'), {
    onDirty: (n) => {
      $('gains-submit').disabled = n === 0;
      $('gains-revert').disabled = n === 0;
      setText('gains-dirty', n ? `${n} field${n > 1 ? 's' : ''} edited, not applied` : '');
      compare.onDirty(n);
    },
  });
  const compare = initGainsCompare({ form, link, log, state });

  function setStatus(text, status) {
    setText('gains-status', text);
    $('gains-status').dataset.status = status == null ? '' : String(status);
  }

  function applyInUse(g, { keepEdits = false } = {}) {
    inUse = g;
    // the controller in use (switchable at rest), not the one the server started with
    setInfo(g && typeof g.controller === 'string' ? `controller ${g.controller}` : '');
    if (keepEdits && form.dirty) {
      form.gains = g;
      form.refreshDirty();
    } else {
      form.setGains(g);
    }
    const enabled = g && g.damping && typeof g.damping.enabled === 'boolean' ? g.damping.enabled : null;
    const t = $('damping-toggle');
    t.disabled = enabled === null;
    t.setAttribute('aria-checked', enabled ? 'true' : 'false');
    setText('damping-state', enabled === null ? '(not reported)' : enabled ? 'on' : 'off');
  }

  async function load() {
    try {
      const r = await rest('GET', '/api/gains');
      if (r.status === 200 && r.body && typeof r.body === 'object') {
        applyInUse(r.body);
        showFormError('gains-error', '', null);
        setStatus('gains in use loaded', '');
      }
    } catch {
      /* retried on the next connection */
    }
  }

  async function patchGains(patch, what, opts = {}) {
    showFormError('gains-error', '', null);
    try {
      const r = await link.command('gains', patch);
      if (r.status >= 200 && r.status < 300) {
        compare.outdated('Gains were applied since this preview: its column "in use" is outdated.');
        if (r.body && typeof r.body === 'object' && !Array.isArray(r.body)) applyInUse(r.body, opts);
        else await load();
        const latest = state();
        setStatus(`${what} applied${latest ? ` at t = ${latest.time.toFixed(2)} s` : ''}`, r.status);
        log(`${what} applied.`, 'ok');
      } else {
        const msg = errorMessage(r);
        showFormError('gains-error', msg, r.status);
        setStatus(`${what} refused, gains unchanged`, r.status);
        log(`${what} refused (${r.status}): ${msg}`, 'error');
      }
      return r;
    } catch (e) {
      showFormError('gains-error', `Not sent: ${e.message}`, null);
      log(`${what} not sent: ${e.message}`, 'error');
      return null;
    }
  }

  $('gains-form').addEventListener('submit', async (ev) => {
    ev.preventDefault();
    const patch = formBody('gains-error', () => form.patch());
    if (!patch) return;
    if (!Object.keys(patch).length) {
      setStatus('nothing changed', '');
      return;
    }
    const btn = $('gains-submit');
    btn.disabled = true;
    await patchGains(patch, 'Gains');
    btn.disabled = form.refreshDirty() === 0;
  });

  $('gains-revert').addEventListener('click', () => {
    if (inUse) form.setGains(inUse);
    showFormError('gains-error', '', null);
    setStatus('edits reverted', '');
  });
  $('gains-reload').addEventListener('click', () => load());

  $('damping-toggle').addEventListener('click', async () => {
    const t = $('damping-toggle');
    const next = t.getAttribute('aria-checked') !== 'true';
    t.disabled = true;
    await patchGains({ damping: { enabled: next } }, `Damping ${next ? 'on' : 'off'}`, { keepEdits: true });
    t.disabled = false;
  });

  return {
    onOpen() {
      if (!form.dirty) load();
    },
    setControllers(names) {
      form.setChoices('controller', names);
    },
  };
}
