// `#/login`: sign in with a user name and password (ACCESS.md), then back to where the user
// was going (`next`). A one-time login link (`csdlab login-link`) signs in without this form.

import * as api from "./api.js";
import { h, routedView } from "./dom.js";
import * as routes from "./routes.js";
import * as session from "./session.js";

export const render = routedView(async (container, { next }, life) => {
  const who = session.current();
  const target = next || routes.editor();
  if (who?.auth === "none") {
    container.replaceChildren(
      h("section", { class: "card login" }, h("h2", {}, "No sign-in here"), h("p", {}, "This server runs without accounts: everyone on this machine is the local admin."), h("a", { href: target }, "Continue")),
    );
    return;
  }

  const user = h("input", { type: "text", id: "login-user", name: "username", autocomplete: "username", required: true, autocapitalize: "none", spellcheck: "false" });
  const password = h("input", { type: "password", id: "login-password", name: "password", autocomplete: "current-password", required: true });
  const button = h("button", { type: "submit", class: "primary" }, "Sign in");
  const error = h("p", { class: "field-error login-error", id: "login-error", role: "alert" });
  let retryTimer = null;
  life.add(() => clearInterval(retryTimer));

  async function submit(event) {
    event.preventDefault();
    clearInterval(retryTimer);
    error.textContent = "";
    user.removeAttribute("aria-invalid");
    password.removeAttribute("aria-invalid");
    if (!user.value.trim() || !password.value) {
      error.textContent = "Enter your user name and password.";
      (user.value.trim() ? password : user).focus();
      return;
    }
    button.disabled = true;
    try {
      const signedIn = await api.login(user.value.trim(), password.value);
      session.setCurrent(signedIn);
      routes.replace(target);
      return;
    } catch (e) {
      if (e instanceof api.ApiError && e.status === 401) {
        error.textContent = "Wrong user name or password.";
        password.setAttribute("aria-invalid", "true");
        password.select();
        password.focus();
      } else if (e instanceof api.ApiError && e.status === 429) {
        tooMany(e.retryAfter);
      } else {
        error.textContent = e instanceof api.ApiError ? `Could not sign in: ${e.message}` : `Could not reach the server: ${e.message}`;
      }
    }
    button.disabled = false;
  }

  /** "Too many attempts", counting down the server's Retry-After. */
  function tooMany(seconds) {
    let left = seconds;
    const say = () => {
      error.textContent = Number.isFinite(left) && left > 0 ? `Too many attempts, try again in ${left} s.` : "Too many attempts, try again later.";
    };
    say();
    if (!Number.isFinite(left)) return;
    retryTimer = setInterval(() => {
      left -= 1;
      if (left <= 0) {
        clearInterval(retryTimer);
        error.textContent = "";
      } else say();
    }, 1000);
  }

  container.replaceChildren(
    h(
      "section",
      { class: "card login" },
      h("h2", { id: "login-title" }, "Sign in to csdlab"),
      who ? h("p", { class: "hint" }, `You are signed in as ${who.user} (${who.role}); signing in again replaces that session.`) : null,
      h(
        "form",
        { class: "login-form", "aria-labelledby": "login-title", "aria-describedby": "login-error", novalidate: true, onsubmit: submit },
        h("div", { class: "field" }, h("label", { for: "login-user" }, "User"), user),
        h("div", { class: "field" }, h("label", { for: "login-password" }, "Password"), password),
        error,
        h("div", { class: "actions" }, button),
      ),
      h("p", { class: "hint" }, "No password? An admin can give you a one-time login link (", h("code", {}, "csdlab login-link --user NAME"), ")."),
    ),
  );
  user.focus();
});
