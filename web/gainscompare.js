// "Preview change" in the gains panel: a standard move run twice on a copy of
// the twin (op `preview`), with the gains in use and with the candidate patch
// (the one Apply would send, as the preview's `gains`); nothing is applied.
// A table compares them; the candidate's lower-is-better figures carry their
// change in % against the gains in use.
import { errorMessage } from './link.js';
import { fixed, vecM, num } from './format.js';
import { $, setText, showFormError, formBody } from './dom.js';
import { PREVIEW_FIGURES, outcomeOf, outcomeText } from './figures.js';

/**
 * The standard move: from the reference now, 0.2 m along +x (−x when +x would
 * end beyond x = 0.3 m), the planner's shortest duration. null before a state.
 */
function standardMove(latest) {
  const r = latest && Array.isArray(latest.reference) && latest.reference.length === 3 && latest.reference.every((x) => num(x) !== null) ? latest.reference : null;
  if (!r) return null;
  const dx = r[0] + 0.2 > 0.3 ? -0.2 : 0.2;
  return { from: r, body: { target: [r[0] + dx, r[1], r[2]], frame: 'reflector' } };
}

/** One column's answer: the figures, or why there are none. */
function compareColumn(r) {
  if (!r || r.status !== 200 || !r.body || typeof r.body !== 'object') return { error: errorMessage(r), status: r ? r.status : null };
  if (r.body.feasible !== true) return { body: r.body, error: r.body.reason || 'infeasible', field: r.body.field };
  return { body: r.body };
}

/** A cell of the comparison; the candidate's lower-is-better figures carry the change against the gains in use. */
function compareCell(f, col, base, name) {
  const td = document.createElement('td');
  td.className = 'num';
  td.dataset.col = name;
  const feasible = col.body && col.body.feasible === true;
  if (!feasible) {
    td.textContent = f.key === 'outcome' ? (col.field ? 'refused' : col.body ? 'infeasible' : 'error') : '—';
    return td;
  }
  td.textContent = f.text(col.body);
  if (!f.better || !base || !base.body || base.body.feasible !== true) return td;
  const x = num(f.value(col.body));
  const y = num(f.value(base.body));
  if (x === null || y === null || y === 0) return td;
  const rel = (x - y) / Math.abs(y);
  if (Math.abs(rel) < 0.005) {
    td.dataset.change = 'same';
    return td;
  }
  td.dataset.change = rel < 0 ? 'better' : 'worse';
  const span = document.createElement('span');
  span.className = 'change';
  span.textContent = ` (${rel > 0 ? '+' : '−'}${fixed(Math.abs(rel) * 100, 0)} %)`;
  td.append(span);
  return td;
}

function setStale(note) {
  $('gains-compare').dataset.stale = String(!!note);
  const p = $('gains-compare-stale');
  p.hidden = !note;
  p.textContent = note;
}

/**
 * Wires "Preview change" for the gains form `form` (a GainsForm); `link`
 * sends the previews, `log(text, kind)` writes to the command log, `state()`
 * is the latest state frame (the move starts at its reference). Returns
 * `onDirty(n)` (the form's edit count changed) and `outdated(note)` (gains
 * were applied: the comparison says so).
 */
export function initGainsCompare({ form, link, log, state }) {
  let previewing = false;
  let comparedPatch = null; // JSON of the patch the comparison shows (null: none shown)
  let seq = 0; // answers to an older comparison are dropped

  /** The patch Apply would send, as a key; null when the form cannot give one. */
  function candidatePatchKey() {
    try {
      return JSON.stringify(form.patch());
    } catch {
      return null;
    }
  }

  function render(inUseReply, candidateReply) {
    const box = $('gains-compare');
    const a = compareColumn(inUseReply);
    const b = compareColumn(candidateReply);
    box.dataset.state = a.error || b.error ? 'error' : 'done';
    box.dataset.candidate = b.field ? 'refused' : b.error ? 'infeasible' : outcomeOf(b.body);
    const errors = [];
    if (b.field) errors.push(`Candidate gains refused, field ${b.field}: ${String(b.error).replace(/^gains: /, '')}`);
    else if (b.error) errors.push(`Candidate: ${b.error}`);
    if (a.error) errors.push(`Gains in use: ${a.error}`);
    showFormError('gains-compare-error', errors.join('\n'), b.field || b.error ? candidateReply?.status : inUseReply?.status);
    const tbody = $('gains-compare-body');
    tbody.replaceChildren(
      ...PREVIEW_FIGURES.filter((f) => f.key !== 'duration').map((f) => {
        const tr = document.createElement('tr');
        tr.dataset.row = f.key;
        const th = document.createElement('th');
        th.scope = 'row';
        th.textContent = f.label;
        tr.append(th, compareCell(f, a, null, 'in_use'), compareCell(f, b, a, 'candidate'));
        return tr;
      }),
    );
    const what = b.field ? `candidate refused (${b.field})` : b.error ? 'candidate infeasible' : `candidate ${outcomeText(b.body)}`;
    log(`Gains preview: ${what}; nothing applied.`, b.error ? 'error' : 'info');
  }

  /** The comparison no longer describes the form or the gains in use: it says so (a pending one is dropped). */
  function outdated(note) {
    const box = $('gains-compare');
    if (box.hidden) return;
    if (box.dataset.state === 'pending') {
      seq++;
      box.hidden = true;
      comparedPatch = null;
      return;
    }
    if (box.dataset.stale !== 'true') setStale(note);
  }

  function onDirty(n) {
    $('gains-preview').disabled = n === 0 || previewing;
    if (comparedPatch !== null && candidatePatchKey() !== comparedPatch) outdated('The gains were edited since this preview: press Preview change again.');
  }

  $('gains-preview').addEventListener('click', async () => {
    const patch = formBody('gains-error', () => form.patch());
    if (!patch) return;
    const move = standardMove(state());
    if (!move) {
      showFormError('gains-error', 'No state from the server yet: the move starts at the reference.', null);
      return;
    }
    const mine = ++seq;
    comparedPatch = JSON.stringify(patch);
    const box = $('gains-compare');
    box.hidden = false;
    box.dataset.state = 'pending';
    setStale('');
    showFormError('gains-compare-error', '', null);
    setText('gains-compare-move', `— ${vecM(move.from)} → ${vecM(move.body.target)}, shortest duration: computing…`);
    previewing = true;
    $('gains-preview').disabled = true;
    const ask = (body) => link.command('preview', body).catch((e) => ({ status: null, body: { message: `Not sent: ${e.message}` } }));
    try {
      const [inUse, candidate] = await Promise.all([ask(move.body), ask({ ...move.body, gains: patch })]);
      if (mine !== seq) return;
      setText('gains-compare-move', `— ${vecM(move.from)} → ${vecM(move.body.target)}, shortest duration`);
      render(inUse, candidate);
    } finally {
      previewing = false;
      $('gains-preview').disabled = form.refreshDirty() === 0;
    }
  });

  return { onDirty, outdated };
}
