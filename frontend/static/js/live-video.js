// The live page's camera: device picker and preview (only with the subject's video consent),
// a MediaRecorder started with the trial whose chunks are uploaded over tus as they arrive
// (tus-upload.js), and the sync of video time to the trial's force time:
//   - the page's clock against the server's by round trips to /media/clock (the one with the
//     shortest round trip; error: half of it);
//   - the server wall-clock time of the trial's force t = 0 from the live samples, each stamped
//     with when it reached the server: t0 = min over messages of (server time - seq / rate);
//   - the capture time of the recording's first frame (requestVideoFrameCallback's
//     captureTime on the preview, the first frame at or after the recorder started).
// offset_s (video time at force t = 0) = t0 - first frame's server time; its estimated error
// adds half the best round trip, one frame and one sample interval. docs/video.md.
import { api, ApiError } from "./api.js";
import { el, fill } from "./dom.js";
import { TusUpload } from "./tus-upload.js";

const CLOCK_ROUNDS = 8;
const TIMESLICE_MS = 1000;
const TYPES = ["video/webm;codecs=vp8", "video/webm;codecs=vp9", "video/webm"];

const nowEpochS = () => (performance.timeOrigin + performance.now()) / 1000;

// The server clock minus this page's, from the round trip with the least delay.
export async function measureClock(rounds = CLOCK_ROUNDS) {
  let best = null;
  for (let i = 0; i < rounds; i += 1) {
    const sent = nowEpochS();
    const { server_time_s: server } = await api("/media/clock");
    const back = nowEpochS();
    const rtt = back - sent;
    if (!best || rtt < best.rtt) best = { rtt, offset: server - (sent + back) / 2 };
  }
  return { offsetS: best.offset, errorS: best.rtt / 2 };
}

export class LiveCamera {
  constructor(root) {
    this.root = root;
    this.picker = root.querySelector("#camera-device");
    this.toggle = root.querySelector("#camera-toggle");
    this.preview = root.querySelector("#camera-preview");
    this.note = root.querySelector("#camera-note");
    this.stream = null;
    this.consented = false;
    this.recorder = null;
    this.upload = null;
    this.firstFrameS = null; // page epoch seconds of the recording's first frame
    this.frameS = 1 / 30;
    this.forceT0 = null; // server epoch seconds of the force's t = 0
    this.rateHz = null;
    this.clock = null;
    this.sync = null; // { offset_s, sync_error_s } once stored (read by the browser tests)
    this.finishing = null;
    this.toggle.addEventListener("click", () => (this.stream ? this.off() : this.on()));
    this.picker.addEventListener("change", () => this.stream && this.on());
    window.forceskillCamera = this; // read by the browser tests
  }

  say(text, kind = "") {
    this.note.textContent = text;
    this.note.classList.toggle("error", kind === "error");
  }

  // Video for this subject only with their consent: otherwise the camera cannot be turned on.
  async consentFor(subjectId) {
    const consent = await api(`/subjects/${subjectId}/consent`);
    this.consented = consent.video;
    this.toggle.disabled = !consent.video;
    if (!consent.video) {
      this.off();
      this.say("No video: this subject has not consented to video (record consent on the subject first).");
    } else this.say(this.stream ? "Camera on: the trial is recorded with it." : "Optional: turn the camera on to record the trial.");
  }

  async on() {
    if (!this.consented) return;
    try {
      const wanted = this.picker.value ? { deviceId: { exact: this.picker.value } } : true;
      const stream = await navigator.mediaDevices.getUserMedia({ video: wanted, audio: false });
      this.off();
      this.stream = stream;
      this.preview.srcObject = stream;
      this.preview.hidden = false;
      await this.preview.play();
      const settings = stream.getVideoTracks()[0].getSettings();
      if (settings.frameRate) this.frameS = 1 / settings.frameRate;
      this.toggle.textContent = "Turn camera off";
      this.say("Camera on: the trial is recorded with it.");
      await this.listDevices(settings.deviceId);
    } catch (error) {
      this.say(`The camera could not be started: ${error.message || error.name}.`, "error");
    }
  }

  off() {
    if (this.recorder) return; // never while recording
    if (this.stream) for (const track of this.stream.getTracks()) track.stop();
    this.stream = null;
    this.preview.srcObject = null;
    this.preview.hidden = true;
    this.toggle.textContent = "Turn camera on";
  }

  async listDevices(current) {
    const devices = (await navigator.mediaDevices.enumerateDevices()).filter((d) => d.kind === "videoinput");
    fill(this.picker, devices.map((d, i) => el("option", { value: d.deviceId, selected: d.deviceId === current }, d.label || `Camera ${i + 1}`)));
    this.picker.disabled = devices.length < 2;
  }

  get recording() {
    return this.recorder !== null || this.finishing !== null;
  }

  // Start recording into `trial` (the camera must be on); chunks go up as they arrive.
  async record(trial) {
    if (!this.stream) return;
    this.rateHz = trial.sample_rate_hz;
    this.clock = await measureClock();
    const type = TYPES.find((t) => MediaRecorder.isTypeSupported(t)) || "";
    this.upload = new TusUpload(trial.id, type.split(";")[0] || "video/webm");
    this.recorder = new MediaRecorder(this.stream, type ? { mimeType: type } : {});
    this.recorder.addEventListener("dataavailable", (event) => this.upload.append(event.data));
    const started = performance.now();
    const firstFrame = (now, frame) => {
      const captured = frame.captureTime ?? frame.expectedDisplayTime ?? now;
      if (captured + 0.5 < started) this.preview.requestVideoFrameCallback(firstFrame);
      else this.firstFrameS = (performance.timeOrigin + captured) / 1000;
    };
    this.preview.requestVideoFrameCallback(firstFrame);
    this.recorder.start(TIMESLICE_MS);
    this.toggle.disabled = true;
    this.picker.disabled = true;
    this.say("Recording: the video is uploaded while you cut.");
  }

  // A live `samples` (or `streaming`) message: its newest sample and when it reached the server.
  sampleArrived(message) {
    const seq = message.seq ? message.seq[message.seq.length - 1] : message.last_seq;
    if (!this.recorder || message.server_time_s == null || seq == null || !this.rateHz) return;
    const t0 = message.server_time_s - seq / this.rateHz;
    if (this.forceT0 !== null && t0 >= this.forceT0) return;
    this.forceT0 = t0;
    if (this.firstFrameS !== null) this.upload.keepSync(this.currentSync()); // kept for a reload
  }

  // The sync as measured so far (see the top of this file).
  currentSync() {
    const firstFrameServer = this.firstFrameS + this.clock.offsetS;
    return {
      offset_s: this.forceT0 - firstFrameServer,
      sync_error_s: this.clock.errorS + this.frameS + 1 / this.rateHz,
    };
  }

  // Stop recording, upload the rest, then store the sync; resolves when all is stored.
  finish() {
    if (!this.finishing && this.recorder) this.finishing = this.finishUpload();
    return this.finishing || Promise.resolve();
  }

  async finishUpload() {
    const stopped = new Promise((resolve) => this.recorder.addEventListener("stop", resolve, { once: true }));
    this.recorder.stop();
    await stopped;
    this.recorder = null;
    this.say("Finishing the video upload…");
    try {
      if (this.forceT0 !== null && this.firstFrameS !== null) this.upload.keepSync(this.currentSync());
      await this.upload.finish(); // stores the sync too, once the video is stored
      this.sync = this.upload.sync;
      this.say("Video stored with the trial.");
    } catch (error) {
      const why = error instanceof ApiError ? error.message : String(error);
      this.say(`The video could not be stored: ${why}.`, "error");
    }
  }
}
