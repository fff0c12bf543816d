// #/exercises: the exercise library (built-ins first, then custom exercises).

import { getAll } from "../api.js";
import { clear, failure, h, num, pageTitle } from "../dom.js";

export async function render(main) {
  pageTitle("Exercises");
  clear(
    main,
    h(
      "div",
      { class: "page-head" },
      h("h1", {}, "Exercises"),
      h(
        "div",
        { class: "actions" },
        h("a", { class: "button", href: "#/exercises/new", id: "new-exercise" }, "New exercise"),
        h("a", { class: "button secondary", href: "#/teach", id: "teach-link" }, "Record a movement"),
      ),
    ),
    h("p", { class: "loading" }, "Loading the library…"),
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
      h("td", {}, x.kind === "builtin" ? "Library" : "Custom"),
      h("td", { class: "num" }, num(x.duration_s, 1)),
      h("td", {}, x.repeatable ? "Yes" : "No"),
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
        h("caption", { class: "visually-hidden" }, "Exercise library"),
        h(
          "thead",
          {},
          h(
            "tr",
            {},
            h("th", { scope: "col" }, "Exercise"),
            h("th", { scope: "col" }, "Description"),
            h("th", { scope: "col" }, "Kind"),
            h("th", { scope: "col", class: "num" }, "Duration (s)"),
            h("th", { scope: "col" }, "Repeatable"),
            h("th", { scope: "col", class: "num" }, "Peak torque (N·m)"),
          ),
        ),
        h("tbody", {}, rows),
      ),
    ),
  );
}
