// StreamSync (src/stream_sync.js) under node's own test runner; run by test/test_stream_sync.py.
import assert from 'node:assert/strict';
import { test } from 'node:test';

import { StreamSync } from '../src/stream_sync.js';

function make(retryMs = 3000) {
  const clock = { t: 0 };
  const asks = [];
  const sync = new StreamSync({ resubscribe: () => asks.push(clock.t), retryMs, now: () => clock.t });
  return { sync, clock, asks };
}

test('a stream that loses nothing is never asked again', () => {
  const { sync, asks } = make();
  sync.received(1, true);
  for (let n = 2; n <= 50; n++) { sync.received(n, false); sync.state(n); }
  assert.deepEqual(asks, []);
  assert.equal(sync.resyncs, 0);
});

test('a gap in the numbers asks for the whole state, once, until it comes', () => {
  const { sync, clock, asks } = make();
  sync.received(1, true);
  sync.received(2, false);
  sync.received(4, false);  // 3 was dropped by the bridge's queue
  assert.deepEqual(asks, [0]);
  assert.equal(sync.synced, false);
  sync.received(5, false);   // more updates before the full one: no second request
  sync.state(5);
  assert.deepEqual(asks, [0]);
  sync.received(6, true);    // the full message: back in step
  sync.received(7, false);
  sync.state(7);
  assert.deepEqual(asks, [0]);
  assert.equal(sync.resyncs, 1);
});

test('a state newer than the last message means the last one was lost', () => {
  const { sync, asks } = make();
  sync.received(1, true);
  sync.state(1);
  assert.deepEqual(asks, []);
  sync.state(2);  // the state comes after message 2 in the same queue: 2 was dropped
  assert.deepEqual(asks, [0]);
  assert.equal(sync.resyncs, 1);
});

test('a full message that never comes is asked for again every retryMs', () => {
  const { sync, clock, asks } = make(3000);
  sync.received(1, true);
  sync.state(2);            // lost: ask
  clock.t = 1000; sync.state(3);
  assert.deepEqual(asks, [0]);
  clock.t = 3000; sync.state(3);  // the full answer was lost too
  assert.deepEqual(asks, [0, 3000]);
  sync.received(4, true);
  clock.t = 9000; sync.state(4);
  assert.deepEqual(asks, [0, 3000]);
});

test('a new connection waits for its first full message, and nothing if nothing was sent', () => {
  const { sync, clock, asks } = make(3000);
  sync.state(0);                    // the bridge has no scene yet
  clock.t = 10000; sync.state(0);
  assert.deepEqual(asks, []);
  sync.reset();
  sync.received(8, false);          // an update before the snapshot of the new subscription
  clock.t = 11000; sync.state(8);
  assert.deepEqual(asks, []);       // within retryMs of the subscription
  clock.t = 13500; sync.state(8);   // the snapshot did not come: ask again
  assert.deepEqual(asks, [13500]);
  sync.received(9, true);
  assert.equal(sync.synced, true);
  assert.equal(sync.resyncs, 0);    // waiting for a first snapshot is not a lost message
});
