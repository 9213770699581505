// The command log (`#command-log`, aria-live): the newest six results of
// commands, newest first, each stamped with the simulated time of the latest
// state frame (the wall clock's time of day before the first).
import { $ } from './dom.js';

const SHOWN = 6;

/**
 * The page's log line writer `log(text, kind)`, kind 'info', 'ok' or 'error'
 * (its CSS class); `state()` is the latest state frame, null before the first.
 */
export function createLog(state) {
  return function log(text, kind = 'info') {
    const latest = state();
    const li = document.createElement('div');
    li.className = kind;
    const t = latest ? `t=${latest.time.toFixed(2)} s` : new Date().toLocaleTimeString();
    const time = document.createElement('span');
    time.className = 'muted';
    time.textContent = `${t} `;
    li.append(time, document.createTextNode(text));
    const ol = $('command-log');
    ol.prepend(li);
    while (ol.children.length > SHOWN) ol.lastChild.remove();
  };
}
