// The Foxglove WebSocket connection to frontend_bridge: subprotocol foxglove.sdk.v1,
// protobuf (advertised FileDescriptorSet) and JSON decoding, services, client publish, and an
// automatic reconnect. Emits decoded messages by topic; knows nothing about the view.
import { FoxgloveClient } from '@foxglove/ws-protocol';
import protobuf from 'protobufjs';
import { FileDescriptorSet } from 'protobufjs/ext/descriptor';

const SUBPROTOCOL = 'foxglove.sdk.v1';
const CALL_TIMEOUT_MS = 10000;
const ACK_TOPIC = 'frontend/ack';   // client channel of the flow control (not forwarded to ROS)
const ACK_PERIOD_MS = 100;

function base64Bytes(text) {
  const raw = atob(text);
  const out = new Uint8Array(raw.length);
  for (let i = 0; i < raw.length; i++) out[i] = raw.charCodeAt(i);
  return out;
}

function decoderFor(channel) {
  if (channel.encoding === 'json') {
    const text = new TextDecoder();
    return (data) => JSON.parse(text.decode(data));
  }
  if (channel.encoding === 'protobuf') {
    const root = protobuf.Root.fromDescriptor(FileDescriptorSet.decode(base64Bytes(channel.schema)));
    const type = root.lookupType(channel.schemaName);
    return (data) => type.toObject(type.decode(data), { longs: Number, defaults: true, arrays: true });
  }
  return null;
}

export class Connection {
  constructor(url, topics, clientTopics) {
    this.url = url;
    this.topics = new Set(topics);          // server channels to subscribe
    this.clientTopics = clientTopics;       // [{topic, schemaName}] to advertise
    this.handlers = new Map();              // topic -> [fn(message, receiveTimeMs)]
    this.statusHandlers = [];
    this.connected = false;
    this.reconnects = 0;
    this.newestLogTimeNs = 0n;              // log time of the newest message handled
    this.acksSent = 0;
    this._retryMs = 500;
    this._open();
    // Flow control (the bridge's haptic_frontend/flow.py): tell the bridge, ten times a
    // second, the newest message handled (its log time: the bridge's own clock). It holds its
    // display channels while this page is more than max_in_flight behind, so a page starved of
    // CPU shows fresh poses instead of a queue that grew in the socket buffers.
    setInterval(() => this._acknowledge(), ACK_PERIOD_MS);
  }

  _acknowledge() {
    const id = this.clientChannels.get(ACK_TOPIC);
    if (!this.connected || id === undefined || this.newestLogTimeNs === this._ackedNs) return;
    this._ackedNs = this.newestLogTimeNs;
    const message = { log_time_s: Number(this.newestLogTimeNs) / 1e9 };
    this.client.sendMessage(id, new TextEncoder().encode(JSON.stringify(message)));
    this.acksSent++;
  }

  on(topic, fn) {
    if (!this.handlers.has(topic)) this.handlers.set(topic, []);
    this.handlers.get(topic).push(fn);
  }

  onStatus(fn) { this.statusHandlers.push(fn); }

  _status(text, level) { for (const fn of this.statusHandlers) fn(text, level); }

  _open() {
    const ws = new WebSocket(this.url, [SUBPROTOCOL]);
    const client = new FoxgloveClient({ ws });
    this.client = client;
    this.subscriptions = new Map();  // subscription id -> {topic, decode}
    this.channels = new Map();       // topic -> {id, decode} of the server channel
    this.services = new Map();       // name -> id
    this.clientChannels = new Map(); // topic -> client channel id
    this.pending = new Map();        // call id -> {resolve, reject, timer}
    this._callId = 1;
    client.on('open', () => {
      this.connected = true;
      this._retryMs = 500;
      this._status('connected', 'good');
      for (const c of this.clientTopics) {
        this.clientChannels.set(c.topic, client.advertise({ topic: c.topic, encoding: 'json', schemaName: c.schemaName }));
      }
      this._ackedNs = undefined;
      this.clientChannels.set(ACK_TOPIC, client.advertise({ topic: ACK_TOPIC, encoding: 'json', schemaName: '' }));
    });
    client.on('advertise', (channels) => {
      for (const channel of channels) {
        if (!this.topics.has(channel.topic)) continue;
        let decode;
        try { decode = decoderFor(channel); } catch (err) { console.error(channel.topic, err); continue; }
        if (!decode) continue;
        this.channels.set(channel.topic, { id: channel.id, decode });
        const id = client.subscribe(channel.id);
        this.subscriptions.set(id, { topic: channel.topic, decode });
      }
    });
    client.on('advertiseServices', (services) => {
      for (const s of services) this.services.set(s.name, s.id);
    });
    client.on('message', ({ subscriptionId, timestamp, data }) => {
      if (timestamp > this.newestLogTimeNs) this.newestLogTimeNs = timestamp;
      const sub = this.subscriptions.get(subscriptionId);
      if (!sub) return;
      const now = Date.now();
      let message;
      try {
        message = sub.decode(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
      } catch (err) { console.error(sub.topic, err); return; }
      for (const fn of this.handlers.get(sub.topic) || []) fn(message, now);
    });
    client.on('serviceCallResponse', (r) => {
      const p = this.pending.get(r.callId);
      if (!p) return;
      this.pending.delete(r.callId);
      clearTimeout(p.timer);
      try { p.resolve(JSON.parse(new TextDecoder().decode(r.data))); } catch (err) { p.reject(err); }
    });
    client.on('serviceCallFailure', (f) => {
      const p = this.pending.get(f.callId);
      if (!p) return;
      this.pending.delete(f.callId);
      clearTimeout(p.timer);
      p.reject(new Error(f.message));
    });
    client.on('status', (s) => this._status(s.message, s.level === 0 ? 'good' : 'warn'));
    client.on('error', (err) => console.warn('websocket error', err));
    client.on('close', () => {
      const wasConnected = this.connected;
      this.connected = false;
      for (const p of this.pending.values()) { clearTimeout(p.timer); p.reject(new Error('disconnected')); }
      this.pending.clear();
      this._status(wasConnected ? 'disconnected, reconnecting' : 'no bridge, retrying', 'bad');
      setTimeout(() => { this.reconnects++; this._open(); }, this._retryMs);
      this._retryMs = Math.min(5000, this._retryMs * 2);
    });
  }

  call(name, request) {
    return new Promise((resolve, reject) => {
      if (!this.connected) { reject(new Error('not connected')); return; }
      const serviceId = this.services.get(name);
      if (serviceId === undefined) { reject(new Error(`the bridge has no service ${name}`)); return; }
      const callId = this._callId++;
      const timer = setTimeout(() => { this.pending.delete(callId); reject(new Error(`${name}: no answer`)); }, CALL_TIMEOUT_MS);
      this.pending.set(callId, { resolve, reject, timer });
      this.client.sendServiceCallRequest({
        serviceId, callId, encoding: 'json', data: new DataView(new TextEncoder().encode(JSON.stringify(request)).buffer),
      });
    });
  }

  // Subscribe to `topic` afresh: the bridge sends a stateful channel's whole state to a new
  // subscriber (see stream_sync.js). Messages still queued for the old subscription are ignored.
  resubscribe(topic) {
    const channel = this.channels.get(topic);
    if (!this.connected || !channel) return false;
    for (const [id, sub] of this.subscriptions) {
      if (sub.topic !== topic) continue;
      this.client.unsubscribe(id);
      this.subscriptions.delete(id);
    }
    this.subscriptions.set(this.client.subscribe(channel.id), { topic, decode: channel.decode });
    return true;
  }

  publish(topic, message) {
    const id = this.clientChannels.get(topic);
    if (!this.connected || id === undefined) return false;
    this.client.sendMessage(id, new TextEncoder().encode(JSON.stringify(message)));
    return true;
  }
}
