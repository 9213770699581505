// The preview card: a goal planned and run on a copy of the twin (op
// `preview`): nothing is sent or moved. One card, placed under the form that
// asked ('goal' or 'pp'); the predicted reflector path is drawn in both views
// as a ghost until a goal is sent or the form changes. Two small plots show
// the predicted cable forces and the swing over the run.
import { errorMessage } from './link.js';
import { ScrollPlot } from './plot.js';
import { mm, smallLength, vecM, norm, num } from './format.js';
import { $, setText, showFormError } from './dom.js';
import { PREVIEW_FIGURES, outcomeOf, outcomeText, previewMeta } from './figures.js';
import { COLORS, FORCE_SERIES, scaled, forceLimits } from './live.js';

function setVerdict(text, status) {
  setText('preview-verdict', text);
  $('preview-verdict').dataset.status = status;
}

function renderFigures(b) {
  const dl = $('preview-figures');
  dl.replaceChildren();
  dl.hidden = !b;
  if (!b) return;
  for (const f of PREVIEW_FIGURES) {
    if (f.compareOnly) continue;
    const dt = document.createElement('dt');
    dt.textContent = f.label;
    const dd = document.createElement('dd');
    dd.className = 'num';
    dd.id = `preview-${f.key}`;
    dd.dataset.testid = dd.id;
    dd.textContent = f.text(b);
    dl.append(dt, dd);
  }
}

/** The releases it would do: "a set down 3.6 µm from the target, at [..] m". */
function renderPlacements(list) {
  const ul = $('preview-placements');
  const items = Array.isArray(list) ? list.filter((p) => p && typeof p.name === 'string') : [];
  ul.hidden = !items.length;
  ul.replaceChildren(
    ...items.map((p) => {
      const li = document.createElement('li');
      li.dataset.payload = p.name;
      const b = document.createElement('b');
      b.textContent = p.name;
      li.append(b, ` set down ${smallLength(p.error)} from its target, at ${vecM(p.position)}`);
      return li;
    }),
  );
}

function setStale(note) {
  const card = $('preview');
  card.dataset.stale = String(!!note);
  const p = $('preview-stale');
  p.hidden = !note;
  p.textContent = note;
}

/**
 * Wires the card. `link` sends the previews, `log(text, kind)` writes to the
 * command log, `views` are the RobotViews the ghost path is drawn in.
 * Returns `ask(form, body, what, canAsk)`, `outdated(form, note)`,
 * `setConfig(config)` (the force limits) and `draw()` (the card's plots).
 */
export function initPreview({ link, log, views }) {
  let seq = 0; // answers to an older preview are dropped
  const plots = {
    forces: new ScrollPlot($('preview-plot-forces'), {
      series: FORCE_SERIES,
      minSpan: 0.5,
      elapsed: true,
    }),
    swing: new ScrollPlot($('preview-plot-swing'), { series: [{ label: 'swing', color: COLORS.violet }], minSpan: 1, zeroBased: true, elapsed: true }),
  };

  function setGhost(points) {
    for (const v of views) v.setGhost(points);
  }

  /**
   * Asks for a preview of `body` for form `form` ('goal' or 'pp'); `what` names
   * it in the card and the log. The form's Preview button is disabled while
   * it runs, and enabled again afterwards when `canAsk()` says so.
   */
  async function ask(form, body, what, canAsk = () => true) {
    const mine = ++seq;
    const card = $('preview');
    $(`${form}-form`).after(card);
    card.hidden = false;
    card.dataset.for = form;
    card.dataset.state = 'pending';
    card.dataset.feasible = '';
    card.dataset.outcome = '';
    setStale('');
    setText('preview-what', `of the ${what}`);
    setVerdict('computing…', '');
    showFormError('preview-reason', '', null);
    setText('preview-meta', '');
    renderFigures(null);
    renderPlacements([]);
    $('preview-plots').hidden = true;
    setGhost([]);
    const btn = $(`${form}-preview`);
    btn.disabled = true;
    try {
      const r = await link.command('preview', body);
      if (mine !== seq) return;
      if (r.status === 200 && r.body && typeof r.body === 'object') show(r.body, what);
      else failed(errorMessage(r), r.status, what);
    } catch (e) {
      if (mine === seq) failed(`Not sent: ${e.message}`, null, what);
    } finally {
      btn.disabled = !canAsk();
    }
  }

  /** The card for an answer of status 200: feasible or not. */
  function show(b, what) {
    const card = $('preview');
    const outcome = outcomeOf(b);
    card.dataset.state = 'done';
    card.dataset.feasible = String(b.feasible === true);
    card.dataset.outcome = outcome;
    setVerdict(b.feasible === true ? `feasible · ${outcomeText(b)}` : 'infeasible', outcome);
    const reason = typeof b.reason === 'string' && b.reason ? b.reason : '';
    const lead = { infeasible: 'Infeasible', aborted: 'Would be aborted', fault: 'Would fault' }[outcome];
    showFormError('preview-reason', lead ? `${lead}: ${reason || 'no reason given'}` : reason, 200);
    setText('preview-meta', previewMeta(b));
    const feasible = b.feasible === true;
    renderFigures(feasible ? b : null);
    renderPlacements(b.placements);
    $('preview-plots').hidden = !feasible;
    const s = feasible && b.samples && typeof b.samples === 'object' ? b.samples : {};
    const time = Array.isArray(s.time) ? s.time : [];
    const f = Array.isArray(s.cable_forces) ? s.cable_forces : [];
    const p = Array.isArray(s.pendulum) ? s.pendulum : [];
    const col = (rows, k) => time.map((_, i) => (Array.isArray(rows[i]) ? num(rows[i][k]) : null));
    const swing = time.map((_, i) => (Array.isArray(p[i]) ? scaled(norm(p[i]), 1e3) : null));
    plots.forces.show(time, [col(f, 0), col(f, 1), col(f, 2)]);
    plots.swing.show(time, [swing]);
    setGhost(feasible && Array.isArray(s.reflector) ? s.reflector : []);
    const track = feasible ? `, max tracking error ${mm(b.max_tracking_error_m)} mm` : `: ${reason}`;
    log(`Preview of the ${what}: ${outcomeText(b)}${track}.`, feasible && outcome === 'succeeded' ? 'info' : 'error');
  }

  /** The card for a refused preview (400, 409, 422) or one not sent. */
  function failed(msg, status, what) {
    const card = $('preview');
    card.dataset.state = 'error';
    card.dataset.feasible = '';
    card.dataset.outcome = '';
    setVerdict(status ? `refused (${status})` : 'not sent', 'infeasible');
    showFormError('preview-reason', msg, status);
    setText('preview-meta', '');
    renderFigures(null);
    renderPlacements([]);
    $('preview-plots').hidden = true;
    setGhost([]);
    log(`Preview of the ${what} refused${status ? ` (${status})` : ''}: ${msg}`, 'error');
  }

  /**
   * The preview no longer says what the form (`form`; null: any) would do: its
   * ghost path goes, the card says so (one still being computed is dropped).
   */
  function outdated(form, note) {
    const card = $('preview');
    if (card.hidden || (form && card.dataset.for !== form)) return;
    setGhost([]);
    if (card.dataset.state === 'pending') {
      seq++;
      card.hidden = true;
      return;
    }
    if (card.dataset.stale !== 'true') setStale(note);
  }

  $('preview-clear').addEventListener('click', () => {
    const card = $('preview');
    seq++;
    card.hidden = true;
    card.dataset.state = '';
    setGhost([]);
    $(`${card.dataset.for || 'goal'}-preview`).focus(); // the card is gone: focus back where it was asked for
  });

  return {
    ask,
    outdated,
    setConfig(config) {
      plots.forces.setLimits(forceLimits(config));
    },
    draw() {
      for (const p of Object.values(plots)) p.draw();
    },
  };
}
