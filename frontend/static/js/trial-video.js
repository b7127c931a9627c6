// The trial report's video beside the force: the video (served with Range, so seeking works),
// the force over trial time (/media/trials/{id}/timeline) with a cursor that follows the video
// as it plays or is scrubbed, and the force events (each incision's start, peak and end, and
// each switch of its fitted velocity regime) that seek the video there when clicked. Video time = force time + offset_s (the stored sync).
import { api } from "./api.js";
import { renderFigure } from "./plots.js";

const SNAP_PX = 6; // an event marker's radius (its size is 9 px) and a little more
const CURSOR = { type: "line", yref: "paper", y0: 0, y1: 1, line: { color: "#d55e00", width: 2 } };

export async function showTrialVideo(trial) {
  const card = document.getElementById("video-card");
  const video = document.getElementById("trial-video");
  if (!trial.video) return null;
  card.hidden = false;
  const sync = trial.video.sync_error_s === null ? "no estimated error"
    : `estimated error ±${(trial.video.sync_error_s * 1000).toFixed(0)} ms`;
  document.getElementById("video-sync").textContent = `Video ${trial.video.duration_s.toFixed(1)} s; `
    + `force t = 0 at video ${trial.video.offset_s.toFixed(3)} s (${sync}).`;
  video.src = trial.video.url;
  if (trial.video.poster_url) video.poster = trial.video.poster_url;
  const timeline = await api(`/media/trials/${trial.id}/timeline`);
  if (!timeline.placed) {
    document.getElementById("video-timeline-note").hidden = false;
    return { video, timeline, plot: null };
  }
  document.getElementById("video-unfitted-note").hidden = timeline.fitted;
  const plot = await renderFigure("fig-timeline", timeline.figure);
  const offset = trial.video.offset_s;
  const events = plot.data.length - 1; // the events trace is the last
  const state = { drawn: null, queued: false };
  const draw = () => {
    state.queued = false;
    const x = video.currentTime - offset;
    if (state.drawn === x) return;
    state.drawn = x;
    window.Plotly.relayout(plot, { shapes: [{ ...CURSOR, x0: x, x1: x }] });
    plot.dataset.cursor = String(x);
  };
  const queue = () => {
    if (!state.queued) {
      state.queued = true;
      requestAnimationFrame(draw);
    }
  };
  for (const name of ["timeupdate", "seeked", "seeking", "loadedmetadata"]) video.addEventListener(name, queue);
  const follow = () => {
    queue();
    video.requestVideoFrameCallback(follow);
  };
  video.requestVideoFrameCallback(follow);
  // A marker sits on the force line, whose samples under it are as close to a click as the
  // marker: plotly may hand over one of them (up to the marker's radius earlier), so a click
  // on the line within SNAP_PX of an event seeks to that event.
  const nearestEvent = (x) => {
    const range = plot.layout.xaxis?.range;
    if (!range) return null;
    const [x0, x1] = range;
    const tolerance = (SNAP_PX * Math.abs(x1 - x0)) / Math.max(plot.clientWidth, 1);
    let best = null;
    for (const t of plot.data[events].customdata) {
      if (Math.abs(t - x) <= tolerance && (best === null || Math.abs(t - x) < Math.abs(best - x))) best = t;
    }
    return best;
  };
  plot.on("plotly_click", (event) => {
    const point = event.points.find((p) => p.curveNumber === events) || event.points[0];
    const t = point.curveNumber === events ? point.customdata : (nearestEvent(point.x) ?? point.x);
    video.currentTime = Math.min(Math.max(0, t + offset), trial.video.duration_s);
  });
  return { video, timeline, plot };
}
