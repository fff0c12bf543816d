// #/exercises: the exercise library (built-ins first, then custom exercises).

import { getAll } from "../api.js";
import { clear, failure, h, num, pageTitle } from "../dom.js";
import { t } from "../i18n.js";

export async function render(main) {
  pageTitle(t("exercises.title"));
  clear(
    main,
    h(
      "div",
      { class: "page-head" },
      h("h1", {}, t("exercises.title")),
      h(
        "div",
        { class: "actions" },
        h("a", { class: "button", href: "#/exercises/new", id: "new-exercise" }, t("exercises.new")),
        h("a", { class: "button secondary", href: "#/teach", id: "teach-link" }, t("exercises.record")),
      ),
    ),
    h("p", { class: "loading" }, t("exercises.loading")),
  );
  let items;
  try {
    items = await getAll("/exercises", { limit: 500 });
  } catch (e) {
    failure(main, e);
    return;
  }
  main.querySelector(".loading").remove();
  const rows = items.map((x) =>
    h(
      "tr",
      {},
      h("th", { scope: "row" }, h("a", { href: `#/exercises/${x.id}` }, x.name)),
      h("td", { class: "description" }, x.description),
      h("td", {}, t(x.kind === "builtin" ? "exercises.kind.builtin" : "exercises.kind.custom")),
      h("td", { class: "num" }, num(x.duration_s, 1)),
      h("td", {}, t(x.repeatable ? "exercises.yes" : "exercises.no")),
      h("td", { class: "num" }, num(Math.max(...x.peak_torque_nm.map(Math.abs)), 1)),
    ),
  );
  main.append(
    h(
      "div",
      { class: "table-wrap" },
      h(
        "table",
        { class: "list exercises" },
        h("caption", { class: "visually-hidden" }, t("exercises.caption")),
        h(
          "thead",
          {},
          h(
            "tr",
            {},
            h("th", { scope: "col" }, t("exercises.col.name")),
            h("th", { scope: "col" }, t("exercises.col.description")),
            h("th", { scope: "col" }, t("exercises.col.kind")),
            h("th", { scope: "col", class: "num" }, t("exercises.col.duration")),
            h("th", { scope: "col" }, t("exercises.col.repeatable")),
            h("th", { scope: "col", class: "num" }, t("exercises.col.peakTorque")),
          ),
        ),
        h("tbody", {}, rows),
      ),
    ),
  );
}
