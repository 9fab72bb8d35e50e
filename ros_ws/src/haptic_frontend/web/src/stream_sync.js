// Keeps the view's copy of a stateful channel (/scene, /tooth_mesh) whole.
//
// The bridge's queue for a slow client drops its oldest messages (message_backlog), and a lost
// /scene or /tooth_mesh message would leave the view wrong for good (a scene never drawn, a
// tooth with holes). Each message of such a channel carries a number (the scene version; the
// tooth's sync entity `sequence`) and says whether it replaces everything (`full`); the ~10 Hz
// /frontend/state gives the bridge's newest number, and it comes after the message it counts
// in the same queue. So a gap in the numbers, or a state newer than the last message, means a
// message was lost: ask again (the caller re-subscribes, and the bridge sends a full message to
// a new subscriber) and wait for that full message, asking again every `retryMs` until it
// comes. No DOM, no three.js: tested under node (test/test_stream_sync.py).

export class StreamSync {
  constructor({ resubscribe, retryMs = 3000, now = () => Date.now() }) {
    this._resubscribe = resubscribe;
    this.retryMs = retryMs;
    this._now = now;
    this.resyncs = 0;     // how many times a lost message made it ask again
    this.reset();
  }

  // A new connection (the numbers start again with the bridge): wait for a full message.
  reset() {
    this.last = 0;
    this.synced = false;
    this._askedAt = this._now();
  }

  // A message numbered `sequence`; `full`: it replaced everything the view held.
  received(sequence, full) {
    if (full) {
      this.synced = true;
    } else if (this.synced && sequence !== this.last + 1) {
      this._lost();
    }
    this.last = sequence;
  }

  // The bridge's newest number, from /frontend/state.
  state(sequence) {
    if (!this.synced) {
      if (!sequence) return;  // the bridge has sent nothing yet
      if (this._now() - this._askedAt >= this.retryMs) this._ask();  // its answer was lost
      return;
    }
    if (sequence > this.last) this._lost();
  }

  _lost() {
    this.synced = false;
    this.resyncs++;
    this._ask();
  }

  _ask() {
    this._askedAt = this._now();
    this._resubscribe();
  }
}
