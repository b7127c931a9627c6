// Rendering the server's plotly figures (window.Plotly from the versioned /vendor/plotly-*.min.js,
// offline), with loading, empty and error states shared by the report pages.
import { ApiError } from "./api.js";
import { el, fill } from "./dom.js";

const CONFIG = {
  responsive: true,
  displaylogo: false,
  modeBarButtonsToRemove: ["select2d", "lasso2d", "autoScale2d"],
  toImageButtonOptions: { format: "png", scale: 2 },
};

// plotly.js: #plotly-js is the deferred script of the pages drawing from the start, or on the
// report pages a preload (fetched at once, not run), run here when the first figure is drawn:
// its 0.6-1 s of evaluation then comes after the report's text, also from the cache.
let plotlyLoaded = null;

function plotly() {
  plotlyLoaded ??= new Promise((resolve, reject) => {
    if (window.Plotly) {
      resolve(window.Plotly);
      return;
    }
    const named = document.getElementById("plotly-js");
    if (!named) {
      reject(new Error("this page does not load plotly.js"));
      return;
    }
    const script = named.tagName === "LINK" ? el("script", { src: named.href }) : named;
    script.addEventListener("load", () => resolve(window.Plotly));
    script.addEventListener("error", () => reject(new Error("plotly.js did not load")));
    if (script !== named) document.head.append(script);
  });
  return plotlyLoaded;
}

// A moment for the browser to paint what is on the page before the next figure is drawn.
function nextPaint() {
  return new Promise((resolve) => {
    if (document.hidden) setTimeout(resolve, 0);
    else requestAnimationFrame(() => setTimeout(resolve, 0));
  });
}

// Figures are drawn one at a time in the order asked, each after a paint: the page's text and
// first figure show while later ones are still drawn.
let drawing = Promise.resolve();

// Draw `figure` (a figure dict from /api/v1/figures/...) into the element with id `id`.
export function renderFigure(id, figure) {
  const drawn = drawing.then(nextPaint).then(() => draw(id, figure));
  drawing = drawn.catch(() => null);
  return drawn;
}

async function draw(id, figure) {
  const element = document.getElementById(id);
  if (!element) return null;
  const card = element.closest(".figure-card");
  if (!figure) {
    element.replaceChildren();
    if (card) card.hidden = true;
    return null;
  }
  if (card) card.hidden = false;
  element.classList.remove("loading");
  element.replaceChildren();
  // The card's heading names the figure on the page; the figure JSON keeps its own title
  // for use elsewhere (exports, the API).
  const layout = { ...figure.layout, title: { text: "" } };
  layout.margin = { ...(layout.margin || {}), t: 24 };
  const Plotly = await plotly();
  await Plotly.newPlot(element, figure.data, layout, CONFIG);
  element.dataset.rendered = "true";
  return element;
}

// Show a figure slot as deliberately empty, with a sentence saying why.
export function emptyFigure(id, message) {
  const element = document.getElementById(id);
  if (!element) return;
  element.classList.remove("loading");
  fill(element, el("p", { class: "empty-state" }, message));
}

// A message a person can act on for a failed report request.
export function explainError(error, what) {
  if (error instanceof ApiError) {
    if (error.status === 401) return `Your session has ended: log in again to see this ${what}.`;
    if (error.status === 403) return `You do not have access to this ${what} (${error.message}).`;
    if (error.status === 404) return `This ${what} does not exist (${error.message}).`;
    if (error.status === 422) return `This ${what} cannot be shown: ${error.message}.`;
    return `Could not load the ${what}: ${error.message}.`;
  }
  return `Could not load the ${what}: the server cannot be reached.`;
}

export function setStatus(element, message, kind = "") {
  element.hidden = !message;
  element.textContent = message || "";
  element.classList.toggle("error", kind === "error");
  element.classList.toggle("busy", kind === "busy");
}

// Plotly figures follow their container: redraw at print width and back.
export function keepFiguresFitted() {
  const resize = () => {
    for (const element of document.querySelectorAll(".figure[data-rendered]")) {
      window.Plotly.Plots.resize(element);
    }
  };
  window.addEventListener("beforeprint", resize);
  window.addEventListener("afterprint", resize);
}

export function formatNumber(value, digits = 2) {
  if (value === null || value === undefined || Number.isNaN(value)) return "—";
  return Number(value).toFixed(digits);
}

export function queryId(name = "id") {
  const raw = new URLSearchParams(location.search).get(name);
  return raw && /^\d+$/.test(raw) ? Number(raw) : null;
}
