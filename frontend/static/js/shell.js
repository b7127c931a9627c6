// The navigation bar shared by every page: links by role, the user, logout.
import { api } from "./api.js";
import { el, fill } from "./dom.js";

const LINKS = [
  { href: "/live", label: "Live", roles: ["admin", "instructor", "trainee"] },
  { href: "/trials", label: "Trials", roles: ["admin", "instructor", "trainee"] },
  { href: "/cohort", label: "Cohort", roles: ["admin", "instructor"] },
  { href: "/subject", label: "My progress", roles: ["trainee"] },
  { href: "/instruments", label: "Instruments", roles: ["admin", "instructor"] },
  { href: "/robot", label: "Robot lab", roles: ["admin", "instructor"] },
  { href: "/campaigns", label: "Campaigns", roles: ["admin", "instructor"] },
  { href: "/rate", label: "Rate", roles: ["instructor", "rater"] },
  { href: "/admin", label: "Admin", roles: ["admin"] },
];

export function renderHeader(me) {
  const header = document.getElementById("site-header");
  header.className = "site-header";
  const nav = LINKS.filter((l) => l.roles.includes(me.role)).map((l) =>
    el("a", { href: l.href, "aria-current": location.pathname === l.href ? "page" : null }, l.label));
  const logout = el("button", { id: "logout", type: "button", class: "link-button" }, "Log out");
  fill(header,
    el("a", { class: "brand", href: me.role === "rater" ? "/rate" : "/trials" }, "force", el("span", {}, "skill")),
    el("nav", { "aria-label": "Main" }, nav),
    el("div", { class: "user" },
      el("span", { id: "user-name" }, me.display_name), " ",
      el("span", { class: "role-badge" }, me.role), " ",
      logout));
  logout.addEventListener("click", async () => {
    await api("/auth/logout", { method: "POST" });
    location.assign("/login");
  });
}
