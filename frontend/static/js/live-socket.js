// The live socket of one trial, reopened by itself after a drop with bounded exponential back-off
// (0.5 s doubling to at most 15 s, reset once a connection is up), so a Wi-Fi hiccup costs a gap
// on the trace, never a dead page. A refusal by the server (close codes 4000-4999: signed out,
// no access, no such trial) is final: retrying cannot help, so it is reported instead.

const FIRST_DELAY_MS = 500;
const MAX_DELAY_MS = 15_000;

export class LiveSocket {
  // handlers: { open(reconnected), message(object), drop(delayMs), refused(code, reason) }
  constructor(trialId, handlers) {
    this.trialId = trialId;
    this.handlers = handlers;
    this.delay = FIRST_DELAY_MS;
    this.opened = false;
    this.closed = false;
    this.socket = null;
    this.timer = null;
    this.reconnects = 0;
  }

  connect() {
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    const socket = new WebSocket(`${scheme}://${location.host}/api/v1/live/trials/${this.trialId}`);
    this.socket = socket;
    socket.addEventListener("open", () => {
      this.delay = FIRST_DELAY_MS;
      this.handlers.open(this.opened);
      this.opened = true;
    });
    socket.addEventListener("message", (event) => this.handlers.message(JSON.parse(event.data)));
    socket.addEventListener("close", (event) => {
      if (this.closed || socket !== this.socket) return;
      if (event.code >= 4000 && event.code < 5000) {
        this.closed = true;
        this.handlers.refused(event.code, event.reason);
        return;
      }
      const wait = this.delay;
      this.delay = Math.min(MAX_DELAY_MS, this.delay * 2);
      this.reconnects += 1;
      this.handlers.drop(wait);
      this.timer = setTimeout(() => this.connect(), wait);
    });
  }

  // Stop for good (the trial is finished or stopped): no reconnection.
  close() {
    this.closed = true;
    clearTimeout(this.timer);
    if (this.socket) this.socket.close();
  }
}
