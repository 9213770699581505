// One WebSocket to the server (`/api/ws`) for state frames and commands, with
// reconnection and backoff; REST helpers for the reads the socket does not carry.

const TOKEN_KEY = 'cabletwin.token';

/** The bearer token kept in sessionStorage ('' when none). */
export function getToken() {
  try {
    return sessionStorage.getItem(TOKEN_KEY) || '';
  } catch {
    return '';
  }
}

/** Stores (or clears, for '') the bearer token in sessionStorage. */
export function setToken(t) {
  try {
    if (t) sessionStorage.setItem(TOKEN_KEY, t);
    else sessionStorage.removeItem(TOKEN_KEY);
  } catch {
    /* storage disabled: the token lives for this page only */
  }
}

function authHeaders() {
  const t = getToken();
  return t ? { Authorization: `Bearer ${t}` } : {};
}

/**
 * A REST call. Resolves to {status, body} for any HTTP answer (body parsed as
 * JSON when it is JSON), rejects only when the server cannot be reached.
 */
export async function rest(method, path, body) {
  const init = { method, headers: { ...authHeaders() }, cache: 'no-store' };
  if (body !== undefined) {
    init.headers['Content-Type'] = 'application/json';
    init.body = JSON.stringify(body);
  }
  const res = await fetch(path, init);
  const text = await res.text();
  let parsed = text;
  try {
    parsed = text ? JSON.parse(text) : null;
  } catch {
    /* not JSON: keep the text */
  }
  return { status: res.status, body: parsed };
}

/** The REST equivalent of each WebSocket command, used while the socket is down. */
function restFor(op, body) {
  switch (op) {
    case 'goal':
      return ['POST', '/api/goals', body];
    case 'cancel':
      return ['DELETE', `/api/goals/${encodeURIComponent(body.id)}`, undefined];
    case 'stop':
      return ['POST', '/api/stop', body && body.quick ? { quick: true } : undefined];
    case 'gains':
      return ['PATCH', '/api/gains', body];
    case 'recover':
      return ['POST', '/api/recover', undefined];
    case 'preview':
      return ['POST', '/api/goals/preview', body];
    default:
      throw new Error(`unknown command ${op}`);
  }
}

const BACKOFF_MS = [500, 1000, 2000, 4000, 8000, 10000];
const REPLY_TIMEOUT_MS = 15000;
const STALL_MS = 3000;

/**
 * The live link. Callbacks:
 * - onState(frame): every state frame;
 * - onStatus({state, retryInMs, detail}): state is 'connecting', 'open',
 *   'stalled' (open but no frame for 3 s) or 'closed' (reconnecting);
 * - onOpen(): after each (re)connection, to reload config, gains and goals.
 */
export class Link {
  constructor({ rate = 30, onState, onStatus, onOpen }) {
    this.rate = rate;
    this.onState = onState;
    this.onStatus = onStatus;
    this.onOpen = onOpen;
    this.ws = null;
    this.seq = 0;
    this.pending = new Map();
    this.attempt = 0;
    this.retryTimer = null;
    this.lastFrameAt = 0;
    this.state = 'connecting';
    this.stallTimer = setInterval(() => this.checkStall(), 500);
  }

  url() {
    const proto = location.protocol === 'https:' ? 'wss:' : 'ws:';
    const q = new URLSearchParams({ rate: String(this.rate) });
    const t = getToken();
    if (t) q.set('token', t);
    return `${proto}//${location.host}/api/ws?${q}`;
  }

  setStatus(state, extra = {}) {
    this.state = state;
    this.onStatus?.({ state, ...extra });
  }

  connect() {
    clearTimeout(this.retryTimer);
    this.retryTimer = null;
    this.setStatus('connecting', { attempt: this.attempt });
    let ws;
    try {
      ws = new WebSocket(this.url());
    } catch (e) {
      this.scheduleRetry(String(e));
      return;
    }
    this.ws = ws;
    let opened = false;
    ws.onopen = () => {
      opened = true;
      this.lastFrameAt = performance.now();
      this.setStatus('open');
      this.onOpen?.();
    };
    ws.onmessage = (ev) => {
      let msg;
      try {
        msg = JSON.parse(ev.data);
      } catch {
        return;
      }
      if (msg && typeof msg === 'object' && 'reply_to' in msg) {
        const p = this.pending.get(msg.reply_to);
        if (p) {
          this.pending.delete(msg.reply_to);
          clearTimeout(p.timer);
          p.resolve({ status: msg.status, body: msg.body, via: 'ws' });
        }
        return;
      }
      this.attempt = 0; // a frame arrived: the server is really back
      this.lastFrameAt = performance.now();
      if (this.state !== 'open') this.setStatus('open');
      this.onState?.(msg && msg.state && typeof msg.state === 'object' ? msg.state : msg);
    };
    ws.onclose = (ev) => {
      if (this.ws !== ws) return; // replaced on purpose (token change)
      this.ws = null;
      for (const [seq, p] of this.pending) {
        clearTimeout(p.timer);
        p.reject(new Error('connection lost before the server answered'));
        this.pending.delete(seq);
      }
      this.scheduleRetry(opened ? `closed (code ${ev.code})` : 'could not connect');
    };
  }

  /** Drops the socket and connects again at once (e.g. after a token change). */
  reconnect() {
    const old = this.ws;
    this.ws = null;
    if (old) old.close();
    this.attempt = 0;
    this.connect();
  }

  scheduleRetry(detail) {
    const base = BACKOFF_MS[Math.min(this.attempt, BACKOFF_MS.length - 1)];
    const delay = Math.round(base * (0.8 + 0.4 * Math.random()));
    this.attempt += 1;
    this.setStatus('closed', { retryInMs: delay, detail });
    this.retryTimer = setTimeout(() => this.connect(), delay);
  }

  checkStall() {
    if (this.state === 'open' && performance.now() - this.lastFrameAt > STALL_MS) {
      this.setStatus('stalled');
    }
  }

  /**
   * Sends a command ({op, ...body}); resolves to {status, body}. Uses the socket
   * when it is open, REST otherwise; rejects when neither reaches the server.
   */
  command(op, body = {}) {
    if (this.ws && this.ws.readyState === WebSocket.OPEN) {
      const seq = ++this.seq;
      return new Promise((resolve, reject) => {
        const timer = setTimeout(() => {
          this.pending.delete(seq);
          reject(new Error(`no answer from the server within ${REPLY_TIMEOUT_MS / 1000} s`));
        }, REPLY_TIMEOUT_MS);
        this.pending.set(seq, { resolve, reject, timer });
        this.ws.send(JSON.stringify({ op, seq, ...body }));
      });
    }
    const [method, path, b] = restFor(op, body);
    return rest(method, path, b).then((r) => ({ ...r, via: 'rest' }));
  }
}

/** The person-readable message of an error answer. */
export function errorMessage(r) {
  const b = r && r.body;
  if (b && typeof b === 'object' && typeof b.message === 'string' && b.message) return b.message;
  if (b && typeof b === 'object' && typeof b.error === 'string') return b.error;
  if (typeof b === 'string' && b) return b;
  return `HTTP ${r ? r.status : '?'}`;
}
