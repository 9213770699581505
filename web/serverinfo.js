// The server's config and health: `GET /api/config` (read at start and on
// each (re)connection; this module is the one owner of the latest config)
// and `GET /api/health`, the footer's server line (plant, controller in use,
// disturbance, control rate, rod) and the top bar's link to the Rerun viewer
// when either answer has `rerun_web_url`.
import { rest } from './link.js';
import { num } from './format.js';
import { $, setText } from './dom.js';

/**
 * Returns `config()` (the latest config, null before the first),
 * `loadConfig()`, `loadHealth()` (resolves to the HTTP status, null when
 * the server is not reachable) and `setInfo(from, text)` (a part of the
 * footer's line: 'health', 'gains' or 'config'). `onConfig(config)` and
 * `onHealth(health)` get each answer read.
 */
export function initServerInfo({ onConfig, onHealth }) {
  let config = null;
  const rerunUrls = {}; // by answer: 'config', 'health'
  const info = {}; // the footer's parts, by source

  async function loadConfig() {
    try {
      const r = await rest('GET', '/api/config');
      if (r.status !== 200 || !r.body || typeof r.body !== 'object') return;
      config = r.body;
      onConfig(config);
      const parts = [];
      if (config.disturbance) parts.push(`disturbance ${config.disturbance}`);
      if (num(config.control_rate_hz) !== null) parts.push(`control ${config.control_rate_hz} Hz`);
      if (num(config.l) !== null) parts.push(`rod ${config.l} m`);
      setInfo('config', parts.join(' · '));
      setRerun(config.rerun_web_url, 'config');
    } catch {
      /* server not reachable: retried on the next connection */
    }
  }

  async function loadHealth() {
    try {
      const r = await rest('GET', '/api/health');
      if (r.status === 200 && r.body && typeof r.body === 'object') {
        setInfo('health', r.body.plant ? `plant ${r.body.plant}` : '');
        onHealth(r.body);
        setRerun(r.body.rerun_web_url, 'health');
      }
      return r.status;
    } catch {
      return null;
    }
  }

  function setRerun(url, from) {
    rerunUrls[from] = typeof url === 'string' && url ? url : null;
    const u = rerunUrls.config || rerunUrls.health;
    const a = $('rerun-link');
    a.hidden = !u;
    if (u) a.href = u;
  }

  function setInfo(from, text) {
    info[from] = text;
    setText('server-info', [info.health, info.gains, info.config].filter(Boolean).join(' · '));
  }

  return { config: () => config, loadConfig, loadHealth, setInfo };
}
