// cabletwin operator page, the entry: creates the shared pieces and wires the
// panels to them. Shared: the live link (link.js), the latest state frame
// (owned here, read through `state()`), the command log (log.js), the robot
// views (live.js, on which other panels draw their layers) and the latest
// config (serverinfo.js, read through `config()`). Each panel is a module
// that owns its own state and is wired by its init function; this file
// passes every frame, every (re)connection and every config to the panels
// that want it, and renders them once per animation frame.
import { Link } from './link.js';
import { refreshRole } from './audit.js';
import { initCalibration, showFidelity } from './calibration.js';
import { num } from './format.js';
import { createLog } from './log.js';
import { initLive } from './live.js';
import { initServerInfo } from './serverinfo.js';
import { initStatus } from './status.js';
import { initConnection } from './connection.js';
import { initPreview } from './preview.js';
import { initGoals } from './goals.js';
import { initPayloads } from './payloads.js';
import { initGains } from './gainspanel.js';
import { initFaults } from './faults.js';

let latest = null; // the latest state frame (null before the first)
let frameDirty = false; // a frame arrived since the last render
/** The latest state frame, for the panels (null before the first). */
const state = () => latest;

const link = new Link({ rate: 30, onState, onStatus: (s) => connection.onStatus(s), onOpen });
const log = createLog(state);
const live = initLive();
const { views } = live;
const server = initServerInfo({
  onConfig: (config) => {
    live.setConfig(config);
    payloads.onConfig();
    preview.setConfig(config);
  },
  onHealth: (health) => {
    faults.setPlant(typeof health.plant === 'string' ? health.plant : '');
    if (Array.isArray(health.controllers)) gains.setControllers(health.controllers);
  },
});
const status = initStatus({ link, state });
const connection = initConnection({ link, log, health: server.loadHealth, onChange: status.renderMode });
const preview = initPreview({ link, log, views });
const goals = initGoals({ link, log, state, config: server.config, views, preview });
const payloads = initPayloads({ state, config: server.config, views, sendGoal: goals.sendGoal, preview });
const gains = initGains({ link, log, state, setInfo: (text) => server.setInfo('gains', text) });
const faults = initFaults({ log });

/** Every state frame: kept, plotted, and the panels that react to a change told (rendering waits for the next animation frame). */
function onState(s) {
  if (!s || typeof s !== 'object' || num(s.time) === null) return;
  latest = s;
  frameDirty = true;
  live.onState(s);
  status.onState(s);
  payloads.onState(s);
  faults.onState(s);
}

/** After each (re)connection: everything read again. */
function onOpen() {
  refreshRole();
  server.loadConfig();
  live.prefill();
  server.loadHealth();
  gains.onOpen();
  goals.refresh();
  payloads.refresh();
  faults.refresh();
}

/** The readouts of the latest frame, once per animation frame when one arrived; the canvases every animation frame. */
function frame() {
  if (frameDirty && latest) {
    frameDirty = false;
    const s = latest;
    status.render(s);
    goals.render(s);
    payloads.render(s);
    showFidelity(s);
    live.render(s);
  }
  live.draw();
  preview.draw();
  requestAnimationFrame(frame);
}

initCalibration((text, ok) => log(text, ok ? 'ok' : 'error'));
server.loadConfig();
payloads.refresh();
link.connect();
requestAnimationFrame(frame);
