// DOM helpers the panels share: element lookup, text that changes only when
// it differs, form error boxes, number fields, tables kept in step with a
// list, and reads that never overlap. Stateless (a `coalesced` read keeps
// its own two flags).

/**
 * `read` (async) made safe to call at any time: never two at once, and a
 * call while one is out (a grip while the list was being polled) runs it
 * once more after it, so the last call's answer is the one shown.
 */
export function coalesced(read) {
  let inFlight = false;
  let again = false;
  const call = async () => {
    if (inFlight) {
      again = true;
      return;
    }
    inFlight = true;
    try {
      await read();
    } finally {
      inFlight = false;
      if (again) {
        again = false;
        call();
      }
    }
  };
  return call;
}

/** The element with id `id` (null when there is none). */
export const $ = (id) => document.getElementById(id);

/** Sets an element's text only when it changes (no layout work otherwise). */
export function setCell(c, t) {
  if (c.textContent !== t) c.textContent = t;
}

/** `setCell` on the element with id `id`, if there is one. */
export function setText(id, text) {
  const e = $(id);
  if (e) setCell(e, text);
}

/** Shows (or with no text clears) a form's error box, with the status for the tests. */
export function showFormError(id, text, status) {
  const e = $(id);
  e.hidden = !text;
  e.textContent = text || '';
  e.dataset.status = status == null ? '' : String(status);
}

/** The number in input `id`, or an error naming the field as `name`. */
export function readNumber(id, name) {
  const v = $(id).value.trim();
  if (v === '') throw new Error(`${name} is empty`);
  const x = Number(v);
  if (!Number.isFinite(x)) throw new Error(`${name} is not a number`);
  return x;
}

/** A form's body from `read()`, or null with the reason shown in `errId`. */
export function formBody(errId, read) {
  try {
    const body = read();
    showFormError(errId, '', null);
    return body;
  } catch (e) {
    showFormError(errId, e.message, null);
    return null;
  }
}

/**
 * Keeps the rows of table `body` in step with `items` (in display order),
 * one row per item keyed by its id in `data-{kind}-id`: rows are made by
 * `make(tr, item, key)` once, filled by `fill(tr, item, key)` each time,
 * moved into order, and the rows of items gone are removed. Rows are
 * reused, so focus and selection survive a refresh.
 */
export function syncRows(body, kind, items, make, fill) {
  const attr = `${kind}Id`;
  const rows = new Map([...body.querySelectorAll(`tr[data-${kind}-id]`)].map((tr) => [tr.dataset[attr], tr]));
  body.querySelector('tr.empty')?.remove();
  let prev = null;
  for (const item of items) {
    const key = String(item.id);
    let tr = rows.get(key);
    if (!tr) {
      tr = document.createElement('tr');
      tr.dataset[attr] = key;
      tr.dataset.testid = `${kind}-row-${key}`;
      make(tr, item, key);
    }
    rows.delete(key);
    fill(tr, item, key);
    const want = prev ? prev.nextSibling : body.firstChild;
    if (want !== tr) body.insertBefore(tr, want);
    prev = tr;
  }
  for (const tr of rows.values()) tr.remove();
}
