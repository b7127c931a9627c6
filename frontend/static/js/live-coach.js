// The guided start of a recording: hands off the blade, a short countdown, the tare, then
// "cut now". The server refuses a tare taken while the blade is pressed or moving (409
// `tare_refused`, nothing zeroed); the coach then says why in the server's words and offers the
// countdown again. `data-step` (hands-off, taring, cut, refused, failed, done) is for the tests.
import { el, fill } from "./dom.js";

const COUNTDOWN_S = 3;

export class TareCoach {
  // container: an element to fill; tare: async () => resolves when the server applied it,
  // throws (ApiError with `code`) when it refused.
  constructor(container, tare) {
    this.root = container;
    this.tare = tare;
    this.title = el("strong", { class: "coach-title" });
    this.text = el("span", { class: "coach-text" });
    this.again = el("button", { type: "button", class: "coach-again", hidden: true }, "Hands off, tare again");
    this.again.addEventListener("click", () => this.countdown());
    fill(container, this.title, this.text, this.again);
    container.setAttribute("role", "status");
    this.timer = null;
    this.waiting = false;
    this.step("done", "", "");
  }

  step(name, title, text) {
    this.root.dataset.step = name;
    this.root.hidden = name === "done";
    this.title.textContent = title;
    this.text.textContent = text;
    this.again.hidden = name !== "refused" && name !== "failed";
  }

  // A new session: lead the trainee through the zeroing once the first samples show.
  begin() {
    this.cancel();
    this.step("hands-off", "Hands off the blade", "Waiting for the scalpel's first samples…");
    this.waiting = true;
  }

  // The first samples arrived: count down, then tare.
  ready() {
    if (!this.waiting) return;
    this.waiting = false;
    this.countdown();
  }

  countdown() {
    this.cancel();
    let left = COUNTDOWN_S;
    const tick = () => {
      if (left === 0) {
        this.timer = null;
        this.now();
        return;
      }
      this.step("hands-off", "Hands off the blade", `Keep it still: zeroing in ${left}…`);
      left -= 1;
      this.timer = setTimeout(tick, 1000);
    };
    tick();
  }

  // Tare at once (the Tare button, or the end of the countdown) and say what came of it.
  async now() {
    this.cancel();
    this.step("taring", "Zeroing…", "Keep the blade still.");
    try {
      await this.tare();
    } catch (error) {
      const refused = error.code === "tare_refused";
      const why = error.message;
      this.step(refused ? "refused" : "failed", refused ? "Not zeroed" : "Tare failed", `${why}.`);
      return false;
    }
    this.step("cut", "Cut now", "Zeroed at rest: make the incisions.");
    return true;
  }

  // The first incision started: the guidance has done its job.
  cutting() {
    if (this.root.dataset.step === "cut") this.step("done", "", "");
  }

  // No guidance (a watched trial, a stopped session).
  reset() {
    this.cancel();
    this.step("done", "", "");
  }

  cancel() {
    this.waiting = false;
    if (this.timer !== null) clearTimeout(this.timer);
    this.timer = null;
  }
}
