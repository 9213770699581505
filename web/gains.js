// The gains form, built from whatever `GET /api/gains` returns: known fields get
// labels and units, unknown numbers/booleans/number arrays are editable under
// their own names, strings with known choices (the controller, from
// `GET /api/health`) are a select, anything else is shown read-only.
// `damping.enabled` is the separate on/off switch, not part of this form.
// Numbers are shown to 12 significant digits; an untouched field keeps the
// exact value in use.

const META = {
  controller: { label: 'Controller', hint: 'switching only at rest (no active goal)' },
  mass_adaptation_s: { label: 'Mass estimate time constant', unit: 's', hint: '0 keeps the model mass; else at least 0.05' },
  integral_band: { label: 'Integrator band', unit: 'm' },
  dither: { label: 'Dither amplitude', unit: '× static friction' },
  dither_hz: { label: 'Dither frequency', unit: 'Hz' },
  dither_vertical: { label: 'Vertical dither (in phase, no pendulum mode)' },
  lead_hold: { label: 'Lead the drives for a held command (τ + h/2)' },
  friction_compensation: { label: 'Coulomb friction feed-forward', unit: 'fraction', hint: '0 to 1' },
  feedforward_tilt: { label: 'Tilted geometric feed-forward' },
  position: { title: 'Position control' },
  'position.poles': { label: 'Closed-loop poles of each axis', unit: '1/s', hint: 'real parts must be < 0' },
  integral: { label: 'Output-feedback integrator gain', unit: '' },
  reflector_integral: { label: 'Reflector integral gain kᵢ,ₚ', unit: '' },
  damping: { title: 'Pendulum damping (LQR)' },
  'damping.q': {
    label: 'Q diagonal (state weights)',
    items: ['x', 'y', 'z', 'θ', 'φ', 'ẋ', 'ẏ', 'ż', 'θ̇', 'φ̇'],
    hint: 'non-negative',
  },
  'damping.q_reflector': { label: 'Reflector deviation weights', items: ['x', 'y', 'z'], hint: 'non-negative' },
  'damping.design': { label: 'Model the LQR is solved on' },
  'damping.r': { label: 'R diagonal (input weights)', items: ['Fx', 'Fy', 'Fz'], hint: 'positive' },
  'damping.highpass_hz': { label: 'High-pass cut-off', unit: 'Hz' },
  'damping.lowpass_hz': { label: 'Low-pass cut-off', unit: 'Hz' },
};
const SKIP = new Set(['damping.enabled']);
const ORDER = ['controller', 'position', 'integral', 'reflector_integral', 'damping'];

const isNum = (v) => typeof v === 'number' && Number.isFinite(v);
/** A number as shown: 12 significant digits, no trailing noise (3.33333333333, not 3.3333333333333335). */
const pretty = (x) => String(Number(x.toPrecision(12)));
const idFor = (path) => `gain-${path.join('-')}`;

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === 'class') e.className = v;
    else if (k === 'text') e.textContent = v;
    else e.setAttribute(k, v === true ? '' : String(v));
  }
  for (const c of children) if (c) e.append(c);
  return e;
}

function orderedKeys(obj, top) {
  const keys = Object.keys(obj);
  if (!top) return keys;
  return [...ORDER.filter((k) => keys.includes(k)), ...keys.filter((k) => !ORDER.includes(k))];
}

/** A shape key: rebuilding is needed only when keys, types or array lengths change. */
function shapeOf(v) {
  if (Array.isArray(v)) return `[${v.map(shapeOf).join(',')}]`;
  if (v && typeof v === 'object') return `{${Object.keys(v).map((k) => `${k}:${shapeOf(v[k])}`).join(',')}}`;
  return typeof v;
}

function setIn(obj, path, value) {
  let o = obj;
  for (let i = 0; i < path.length - 1; i++) o = o[path[i]] ??= {};
  o[path[path.length - 1]] = value;
}

export class GainsForm {
  /** @param {HTMLElement} container the element the fields go into */
  constructor(container, { onDirty, choices = {} } = {}) {
    this.container = container;
    this.onDirty = onDirty;
    this.choices = choices;
    this.fields = [];
    this.shape = null;
    this.gains = null;
  }

  /** The allowed values of a string field (e.g. `controller`); rebuilds the form. */
  setChoices(key, values) {
    this.choices = { ...this.choices, [key]: values };
    this.shape = null;
    if (this.gains) this.setGains(this.gains);
  }

  /** Shows `gains` as the values in use (clears any edits). */
  setGains(gains) {
    this.gains = gains;
    const shape = shapeOf(gains);
    if (shape !== this.shape) {
      this.shape = shape;
      this.build(gains);
    }
    for (const f of this.fields) f.set(this.valueAt(f.path));
    this.refreshDirty();
  }

  valueAt(path) {
    let v = this.gains;
    for (const k of path) v = v == null ? undefined : v[k];
    return v;
  }

  build(gains) {
    this.fields = [];
    this.container.replaceChildren();
    const general = el('fieldset', { class: 'gain-group' }, el('legend', { text: 'Integrators and other gains' }));
    const groups = [];
    for (const k of orderedKeys(gains, true)) {
      const v = gains[k];
      if (v && typeof v === 'object' && !Array.isArray(v)) groups.push(this.group([k], v));
      else this.leaf([k], v, general);
    }
    // position first, then the scalar gains, then damping and extra groups
    const pos = groups.findIndex((g) => g.dataset.path === 'position');
    const out = [];
    if (pos >= 0) out.push(groups.splice(pos, 1)[0]);
    if (general.children.length > 1) out.push(general);
    out.push(...groups);
    this.container.append(...out);
  }

  group(path, obj) {
    const key = path.join('.');
    const meta = META[key] || {};
    const fs = el('fieldset', { class: 'gain-group', 'data-path': key }, el('legend', { text: meta.title || key }));
    for (const k of orderedKeys(obj, false)) {
      const p = [...path, k];
      const v = obj[k];
      if (SKIP.has(p.join('.'))) continue;
      if (v && typeof v === 'object' && !Array.isArray(v)) fs.append(this.group(p, v));
      else this.leaf(p, v, fs);
    }
    return fs;
  }

  leaf(path, v, parent) {
    const key = path.join('.');
    const meta = META[key] || {};
    const id = idFor(path);
    const labelText = meta.label || key;
    const unit = meta.unit ? ` [${meta.unit}]` : '';
    const hintId = meta.hint ? `${id}-hint` : null;
    const hint = meta.hint ? el('span', { class: 'hint', id: hintId, text: meta.hint }) : null;

    const choices = this.choices[key];
    if (typeof v === 'string' && Array.isArray(choices) && choices.includes(v)) {
      const select = el('select', { id, 'aria-describedby': hintId, 'data-testid': id });
      for (const c of choices) select.append(el('option', { value: c, text: c }));
      const row = el('div', { class: 'field' }, el('label', { for: id, text: labelText }), select, hint);
      parent.append(row);
      select.addEventListener('change', () => this.refreshDirty());
      this.fields.push({
        path,
        row,
        set: (x) => {
          select.value = x;
        },
        read: () => select.value,
        same: (x) => x === this.valueAt(path),
      });
    } else if (isNum(v)) {
      const input = el('input', { id, type: 'number', step: 'any', inputmode: 'decimal', 'aria-describedby': hintId, 'data-testid': id });
      const row = el('div', { class: 'field' }, el('label', { for: id, text: labelText + unit }), input, hint);
      parent.append(row);
      input.addEventListener('input', () => this.refreshDirty());
      let shown = null;
      let exact = null;
      this.fields.push({
        path,
        row,
        set: (x) => {
          exact = x;
          shown = isNum(x) ? pretty(x) : String(x);
          input.value = shown;
        },
        read: () => {
          if (input.value === shown) return exact;
          if (input.value.trim() === '') throw new Error(`${labelText} is empty`);
          const x = Number(input.value);
          if (!Number.isFinite(x)) throw new Error(`${labelText} is not a number`);
          return x;
        },
        same: (x) => x === this.valueAt(path),
      });
    } else if (typeof v === 'boolean') {
      const input = el('input', { id, type: 'checkbox', 'data-testid': id });
      const row = el('div', { class: 'field check' }, input, el('label', { for: id, text: labelText }));
      parent.append(row);
      input.addEventListener('change', () => this.refreshDirty());
      this.fields.push({
        path,
        row,
        set: (x) => {
          input.checked = !!x;
        },
        read: () => input.checked,
        same: (x) => x === this.valueAt(path),
      });
    } else if (Array.isArray(v) && v.length && v.every(isNum)) {
      const fs = el('fieldset', { class: 'field array', 'aria-describedby': hintId }, el('legend', { text: labelText + unit }));
      const cols = v.length % 5 === 0 ? 5 : v.length % 3 === 0 ? 3 : Math.min(v.length, 5);
      const cells = el('div', { class: 'cells', style: `--cols: ${cols}` });
      const inputs = v.map((_, i) => {
        const cid = `${id}-${i}`;
        const input = el('input', { id: cid, type: 'number', step: 'any', inputmode: 'decimal', 'data-testid': cid });
        input.addEventListener('input', () => this.refreshDirty());
        cells.append(el('div', { class: 'cell' }, el('label', { for: cid, text: meta.items?.[i] ?? `${i + 1}` }), input));
        return input;
      });
      fs.append(cells);
      if (hint) fs.append(hint);
      parent.append(fs);
      let shown = [];
      let exact = [];
      this.fields.push({
        path,
        row: fs,
        set: (x) => {
          exact = [...x];
          shown = x.map((y) => (isNum(y) ? pretty(y) : String(y)));
          inputs.forEach((inp, i) => (inp.value = shown[i]));
        },
        read: () =>
          inputs.map((inp, i) => {
            if (inp.value === shown[i]) return exact[i];
            const name = `${labelText} ${meta.items?.[i] ?? i + 1}`;
            if (inp.value.trim() === '') throw new Error(`${name} is empty`);
            const x = Number(inp.value);
            if (!Number.isFinite(x)) throw new Error(`${name} is not a number`);
            return x;
          }),
        same: (x) => {
          const o = this.valueAt(path);
          return Array.isArray(o) && o.length === x.length && x.every((y, i) => y === o[i]);
        },
      });
    } else {
      // read-only: strings, null, nested or mixed arrays
      const out = el('output', { id, 'data-testid': id, class: 'readonly' });
      const row = el('div', { class: 'field' }, el('span', { class: 'label', id: `${id}-label`, text: `${labelText} (read-only)` }), out);
      out.setAttribute('aria-labelledby', `${id}-label`);
      parent.append(row);
      this.fields.push({
        path,
        row,
        readonly: true,
        set: (x) => {
          out.textContent = typeof x === 'string' ? x : JSON.stringify(x);
        },
      });
    }
  }

  /** Marks edited fields; returns the number of edited fields. */
  refreshDirty() {
    let n = 0;
    for (const f of this.fields) {
      if (f.readonly) continue;
      let changed;
      try {
        changed = !f.same(f.read());
      } catch {
        changed = true;
      }
      f.row.classList.toggle('changed', changed);
      if (changed) n++;
    }
    this.onDirty?.(n);
    return n;
  }

  /** True when the operator has edited something not yet applied. */
  get dirty() {
    return this.fields.some((f) => f.row.classList.contains('changed'));
  }

  /** The PATCH body of the edited fields (nested, arrays whole). Throws on an empty or non-numeric input. */
  patch() {
    const p = {};
    for (const f of this.fields) {
      if (f.readonly) continue;
      const v = f.read();
      if (!f.same(v)) setIn(p, f.path, v);
    }
    return p;
  }
}
