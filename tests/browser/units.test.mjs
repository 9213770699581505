// Unit tests of the page's DOM-free modules (no browser, no server):
//   node --test tests/browser/
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { mm, smallLength, mrad, deg, fixed, norm, vecM } from '../../web/format.js';
import { telemetrySeries } from '../../web/telemetry.js';
import { niceTicks, ScrollPlot } from '../../web/plot.js';
import { forceColor } from '../../web/robotview.js';
import { sensorHealth, sensorBadgeText, degradedNote, degradedBadgeText, faultBody, faultText, faultSpan, sensorName } from '../../web/sensors.js';

test('lengths are shown in mm with µm resolution', () => {
  assert.equal(mm(0.05), '50.000');
  assert.equal(mm(-0.0000004), '0.000'); // no "-0.000"
  assert.equal(mm(1.5623456, 2), '1562.35');
  assert.equal(mm(null), '—');
  assert.equal(mm(NaN), '—');
});

test('small lengths pick µm, mm or m', () => {
  assert.equal(smallLength(15e-6), '15.0 µm');
  assert.equal(smallLength(0.0049), '4.900 mm');
  assert.equal(smallLength(1.25), '1.2500 m');
  assert.equal(smallLength(0), '0.0 µm');
  assert.equal(smallLength(undefined), '—');
});

test('angles in mrad and degrees', () => {
  assert.equal(mrad(0.0123), '12.30');
  assert.equal(deg(Math.PI / 2), '90.00');
  assert.equal(mrad(-1e-7), '0.00');
});

test('norm and vectors', () => {
  assert.equal(norm([3, 4, 0]), 5);
  assert.ok(Math.abs(norm([3e-6, 0, 4e-6]) - 5e-6) < 1e-18);
  assert.equal(norm([1, null, 2]), null);
  assert.equal(norm([]), null);
  assert.equal(vecM([0.05, 0, 0.7]), '[0.050, 0.000, 0.700] m');
  assert.equal(fixed(2.345, 1), '2.3');
});

test('nice ticks are 1, 2 or 5 times a power of ten', () => {
  assert.deepEqual(niceTicks(0, 10, 5), { step: 2, ticks: [0, 2, 4, 6, 8, 10] });
  const t = niceTicks(-0.013, 0.021, 4);
  assert.equal(t.step, 0.01);
  const close = (a, b) => a.length === b.length && a.every((v, i) => Math.abs(v - b[i]) < 1e-12);
  assert.ok(close(t.ticks, [-0.01, 0, 0.01, 0.02]), `ticks ${t.ticks}`);
  assert.equal(t.ticks[1], 0); // exactly zero, not 1.7e-18
});

test('cable colour runs blue at force_min to red at force_max, clamped', () => {
  assert.equal(forceColor(0.5, 0.5, 50), 'hsl(220 75% 42%)');
  assert.equal(forceColor(50, 0.5, 50), 'hsl(0 75% 36%)');
  assert.equal(forceColor(80, 0.5, 50), forceColor(50, 0.5, 50));
  assert.equal(forceColor(-3, 0.5, 50), forceColor(0.5, 0.5, 50));
  assert.equal(forceColor(null, 0.5, 50), '#6b7280');
});

const want = {
  time: [1, 2],
  theta: [0.01, 0.02],
  phi: [-0.02, -0.01],
  forces: [
    [3, 3.5],
    [4, 4.5],
    [5, 5.5],
  ],
  error: [
    [1e-3, 0],
    [0, 2e-3],
    [0, 0],
  ],
};

const answer = {
  sample_rate_hz: 100,
  time: [1, 2],
  pendulum: { theta: [0.01, 0.02], phi: [-0.02, -0.01], theta_dot: [0, 0], phi_dot: [0, 0] },
  cable_forces: [
    [3, 4, 5],
    [3.5, 4.5, 5.5],
  ],
  tracking_error: [
    [1e-3, 0, 0],
    [0, 2e-3, 0],
  ],
};

test('telemetry: the columns of the answer become the plotted series', () => {
  assert.deepEqual(telemetrySeries(answer), want);
});

test('telemetry: missing or malformed columns are null, no time is no answer', () => {
  const s = telemetrySeries({ time: [1, 2, 3], pendulum: { theta: [0, 0, 0] } });
  assert.deepEqual(s.theta, [0, 0, 0]);
  assert.equal(s.phi, null);
  assert.equal(s.forces, null);
  assert.equal(telemetrySeries({ pendulum: { theta: [1] } }), null);
  assert.equal(telemetrySeries({ time: [] }), null);
  assert.equal(telemetrySeries('nope'), null);
  // a column of the wrong length, or rows that are not [x, y, z], are not used
  assert.equal(telemetrySeries({ time: [1, 2], pendulum: { theta: [0] } }).theta, null);
  assert.equal(telemetrySeries({ ...answer, cable_forces: [[3, 4], [3, 4]] }).forces, null);
});

test('telemetry: long answers are decimated, keeping the last sample', () => {
  const n = 10001;
  const time = Array.from({ length: n }, (_, i) => i * 1e-3);
  const s = telemetrySeries({ time, pendulum: { theta: time.map((t) => 2 * t) } }, 2000);
  assert.ok(s.time.length <= 2001, `kept ${s.time.length}`);
  assert.equal(s.time[s.time.length - 1], time[n - 1]);
  assert.equal(s.theta[s.theta.length - 1], 2 * time[n - 1]);
  assert.equal(s.time.length, s.theta.length);
});

test('a preview plot labels its time axis in seconds from the start of the record', () => {
  const scrolling = ScrollPlot.prototype.timeTicks.call({ elapsed: false, window: 20 }, 20, 300);
  assert.deepEqual(
    scrolling.map((t) => t.label),
    ['-20 s', '-15 s', '-10 s', '-5 s', 'now'],
  );
  const record = ScrollPlot.prototype.timeTicks.call({ elapsed: true }, 5.1, 300);
  assert.equal(record[0].at, 0);
  assert.equal(record[0].label, '0 s');
  assert.ok(record.every((t) => t.at >= 0 && t.at <= 5.1), JSON.stringify(record));
  assert.deepEqual(
    record.map((t) => t.label),
    ['0 s', '1 s', '2 s', '3 s', '4 s', '5 s'],
  );
  assert.equal(record[record.length - 1].align, 'right'); // 5 s sits at the right edge: its label ends there
});

test('sensor health: badges carry a symbol and a word, degraded names the sensors out', () => {
  assert.equal(sensorName('tracker', 1), 'T2');
  assert.equal(sensorName('encoder', 0), 'E1');
  assert.equal(sensorBadgeText('T1', 'ok'), 'T1 ✓');
  assert.equal(sensorBadgeText('T2', 'no_beam'), 'T2 ✕ no beam');
  assert.equal(sensorBadgeText('E3', 'missing'), 'E3 ✕ missing');
  assert.equal(sensorBadgeText('T3', 'rejected'), 'T3 ! rejected');
  assert.equal(sensorBadgeText('T4', undefined), 'T4 —');
  const h = sensorHealth({ trackers: ['ok', 'no_beam', 'rejected', 'ok'], encoders: ['ok', 'missing', 'ok'], degraded: true });
  assert.deepEqual(h.bad, ['T2', 'T3', 'E2']);
  assert.equal(h.trackersOk, 2);
  assert.equal(h.pendulumModel, true, 'two trackers in use: the reflector comes from the pendulum model');
  assert.equal(degradedBadgeText(h), '⚠ degraded: T2, T3, E2');
  assert.match(degradedNote(h), /^Degraded: 2 of 4 trackers and 2 of 3 encoders in use\. With fewer than three trackers/);
  const one = sensorHealth({ trackers: ['ok', 'no_beam', 'ok', 'ok'], encoders: ['ok', 'ok', 'ok'], degraded: true });
  assert.equal(one.pendulumModel, false);
  assert.equal(degradedNote(one), 'Degraded: 3 of 4 trackers and 3 of 3 encoders in use.');
  assert.equal(degradedNote(sensorHealth({ trackers: ['ok', 'ok', 'ok', 'ok'], encoders: ['ok', 'ok', 'ok'], degraded: false })), '');
  assert.equal(sensorHealth(undefined), null);
  assert.deepEqual(sensorHealth({}).trackers, ['', '', '', '']);
});

test('fault bodies: index a number, magnitude from mm to m and only where it applies', () => {
  assert.deepEqual(faultBody({ sensor: 'tracker', index: '1', kind: 'beam_loss', duration: '5', magnitudeMm: '10' }), { sensor: 'tracker', index: 1, kind: 'beam_loss', duration: 5 });
  assert.deepEqual(faultBody({ sensor: 'encoder', index: '2', kind: 'outlier', duration: '0', magnitudeMm: '5000' }), { sensor: 'encoder', index: 2, kind: 'outlier', duration: 0, magnitude: 5 });
  assert.deepEqual(faultBody({ sensor: 'tracker', index: '0', kind: 'stuck', duration: '1', magnitudeMm: '-2.5' }), { sensor: 'tracker', index: 0, kind: 'stuck', duration: 1, magnitude: -0.0025 });
  assert.equal('magnitude' in faultBody({ sensor: 'tracker', index: '0', kind: 'stuck', duration: '1', magnitudeMm: ' ' }), false, 'empty: the server takes 0');
  assert.throws(() => faultBody({ sensor: 'tracker', index: '0', kind: 'stuck', duration: '', magnitudeMm: '1' }), /duration is empty/);
  assert.throws(() => faultBody({ sensor: 'tracker', index: '0', kind: 'outlier', duration: '1', magnitudeMm: 'abc' }), /magnitude is not a number/);
  assert.equal(faultText({ kind: 'beam_loss', duration: 5, magnitude: 0 }), 'beam loss, 5 s');
  assert.equal(faultText({ kind: 'outlier', duration: 0, magnitude: 0.01 }), 'outlier +10.0 mm, one sample');
  assert.equal(faultText({ kind: 'stuck', duration: 2.5, magnitude: -0.002 }), 'stuck −2.0 mm, 2.5 s');
  assert.equal(faultSpan({ start: 55.725, end: 60.725 }), '55.7–60.7');
});
