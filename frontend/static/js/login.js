// Log in, then go where the user was headed (only same-site paths).
import { api, ApiError } from "./api.js";

const HOME = "/trials";
const ROLE_HOME = { rater: "/rate" }; // a rater reaches only their campaigns' queues

// `next` only if it is a path on this site: one leading "/", no backslash or control character
// (browsers read "/\host" and "/<tab>/host" as "//host"), and it resolves to this origin.
function sameOriginPath(next, home = HOME) {
  if (typeof next !== "string" || !next.startsWith("/") || next.startsWith("//")) return home;
  const unsafe = [...next].some((c) => c === "\\" || c.charCodeAt(0) < 0x20 || c.charCodeAt(0) === 0x7f);
  if (unsafe) return home;
  let url;
  try {
    url = new URL(next, location.origin);
  } catch {
    return home;
  }
  if (url.origin !== location.origin) return home;
  return url.pathname + url.search + url.hash;
}

const form = document.getElementById("login-form");
const error = document.getElementById("login-error");

form.addEventListener("submit", async (event) => {
  event.preventDefault();
  error.hidden = true;
  const button = document.getElementById("login-submit");
  button.disabled = true;
  button.textContent = "Logging in…";
  try {
    const me = await api("/auth/login", {
      method: "POST",
      body: { email: form.email.value, password: form.password.value },
    });
    const next = new URLSearchParams(location.search).get("next");
    location.assign(sameOriginPath(next, ROLE_HOME[me.role] || HOME));
  } catch (err) {
    error.textContent = err instanceof ApiError ? err.message : "The server cannot be reached.";
    error.hidden = false;
    button.disabled = false;
    button.textContent = "Log in";
  }
});
