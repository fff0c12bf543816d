// Where a run drives an arm: the simulated ETS-MARSE, or the robot over the hardware
// link (its host, port and stale limit). One set of fields for every form that starts
// a run (the session form, teach and replay): the choice, the robot's fields shown for
// it only, the clock held to real time for it (the robot has no other), and what the
// API takes (`plant`), checked here first with the fields' errors.

import { field, h, options } from "./dom.js";
import { t } from "./i18n.js";

// {choice: the labelled <select>'s wrap, robot: the robot's fields, read(fields) → the
// `plant` body (adding a problem per field to `fields`)}. `clock`: the form's clock
// <select>, whose "fast" is refused for the robot.
export function plantFields(clock) {
  const plant = options(
    h("select", { name: "plant" }),
    [
      ["sim", t("live.new.plant.sim")],
      ["hardware", t("live.new.plant.hardware")],
    ],
    "sim",
  );
  const host = h("input", { name: "host", autocomplete: "off", spellcheck: "false" });
  const port = h("input", { name: "port", type: "number", min: "1", max: "65535", step: "1" });
  const stale = h("input", { name: "stale_ms", type: "number", min: "5", max: "100", step: "1" });
  const robot = h(
    "div",
    { class: "grid", hidden: true },
    field(t("live.new.host"), host, { field: "plant.host", hint: t("live.new.hostHint") }).wrap,
    field(t("live.new.port"), port, { field: "plant.port" }).wrap,
    field(t("live.new.stale"), stale, {
      field: "plant.stale_ms",
      hint: t("live.new.staleHint"),
    }).wrap,
  );
  const changed = () => {
    robot.hidden = plant.value !== "hardware";
    if (plant.value === "hardware") clock.value = "realtime";
    clock.querySelector('option[value="fast"]').disabled = plant.value === "hardware";
  };
  plant.addEventListener("change", changed);

  function read(fields) {
    if (plant.value !== "hardware") return { kind: "sim" };
    if (!host.value.trim()) fields["plant.host"] = [t("live.new.check.host")];
    const p = Number(port.value);
    if (!port.value || !Number.isInteger(p) || p < 1 || p > 65535)
      fields["plant.port"] = [t("live.new.check.port")];
    const body = { kind: "hardware", host: host.value.trim(), port: p };
    if (stale.value) body.stale_ms = Number(stale.value);
    return body;
  }

  const choice = field(t("live.new.plant"), plant, { field: "plant.kind" }).wrap;
  return { choice, robot, read, isRobot: () => plant.value === "hardware", select: plant };
}
