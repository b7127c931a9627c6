// Log in, then go where the user was headed (only same-site paths).
import { api, ApiError } from "./api.js";

const form = document.getElementById("login-form");
const error = document.getElementById("login-error");

form.addEventListener("submit", async (event) => {
  event.preventDefault();
  error.hidden = true;
  const button = document.getElementById("login-submit");
  button.disabled = true;
  button.textContent = "Logging in…";
  try {
    await api("/auth/login", {
      method: "POST",
      body: { email: form.email.value, password: form.password.value },
    });
    const next = new URLSearchParams(location.search).get("next") || "/trials";
    location.assign(next.startsWith("/") && !next.startsWith("//") ? next : "/trials");
  } catch (err) {
    error.textContent = err instanceof ApiError ? err.message : "The server cannot be reached.";
    error.hidden = false;
    button.disabled = false;
    button.textContent = "Log in";
  }
});
