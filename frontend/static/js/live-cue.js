// The alarm cue: a short tone when the force crosses the instructor's alarm (off until the user
// turns it on, as browsers allow sound only after a gesture; the choice is kept in this browser).
// Fading feedback across trials is the server's "faded" schedule (live-schedule.js), the only one.

const SOUND_KEY = "forceskill.live.sound";

export class AlarmSound {
  // button: the toggle; its aria-pressed shows the state, data-beeps counts tones started.
  constructor(button) {
    this.button = button;
    this.context = null;
    this.beeps = 0;
    this.on = localStorage.getItem(SOUND_KEY) === "on";
    button.addEventListener("click", () => this.toggle());
    // A remembered "on" still needs a gesture before the browser lets the page make a sound.
    document.addEventListener("pointerdown", () => this.unlock(), { once: true });
    this.show();
  }

  toggle() {
    this.on = !this.on;
    localStorage.setItem(SOUND_KEY, this.on ? "on" : "off");
    if (this.on) this.unlock();
    this.show();
  }

  unlock() {
    if (!this.on) return;
    if (!this.context) this.context = new AudioContext();
    if (this.context.state === "suspended") this.context.resume();
  }

  show() {
    this.button.setAttribute("aria-pressed", String(this.on));
    this.button.textContent = this.on ? "Sound cue: on" : "Sound cue: off";
    this.button.dataset.beeps = String(this.beeps);
  }

  // A 150 ms 880 Hz tone with soft edges (no click).
  beep() {
    if (!this.on || !this.context) return;
    const ctx = this.context;
    const oscillator = ctx.createOscillator();
    const gain = ctx.createGain();
    oscillator.frequency.value = 880;
    gain.gain.setValueAtTime(0, ctx.currentTime);
    gain.gain.linearRampToValueAtTime(0.25, ctx.currentTime + 0.01);
    gain.gain.linearRampToValueAtTime(0, ctx.currentTime + 0.15);
    oscillator.connect(gain).connect(ctx.destination);
    oscillator.start();
    oscillator.stop(ctx.currentTime + 0.16);
    this.beeps += 1;
    this.button.dataset.beeps = String(this.beeps);
  }
}
