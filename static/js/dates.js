// Dates and times as the clinic reads them. The API speaks ISO-8601 UTC everywhere;
// the pages show every date and time in the clinic's time zone (GET /clinic, the
// server's EXOREHAB_CLINIC_TZ), whatever the computer showing them is set to.
//
//   await loadClinicZone()   once per page, before formatting (cached; "UTC" if unknown)
//   dateTime(iso)            "2 Mar 2026, 00:30"      date(iso)  "2 Mar 2026"
//   dayOf(iso)               "2026-03-02" (the clinic's calendar day)
//   timeEl(iso, withTime)    a <time datetime="…"> element holding one of the above

import { get } from "./api.js";
import { locale } from "./i18n.js";

let zone = null;
let loading = null;
let clinic = null; // the last GET /clinic answer

export function clinicZone() {
  return zone || "UTC";
}

// For tests, and for a page that learns the zone another way (the progress answer).
export function setClinicZone(name) {
  zone = name || null;
}

export async function loadClinicZone() {
  if (zone) return zone;
  await loadClinic();
  return clinicZone();
}

// GET /clinic, once: {time_zone, language, languages} (null if it could not be read;
// tried again at the next call).
export async function loadClinic() {
  if (clinic) return clinic;
  loading ||= get("/clinic")
    .then((c) => {
      clinic = c;
      zone ||= c.time_zone;
      return c;
    })
    .catch(() => {
      loading = null;
      return null;
    });
  return loading;
}

function formatter(options) {
  return new Intl.DateTimeFormat(locale(), { timeZone: clinicZone(), ...options });
}

function parse(iso) {
  if (iso === null || iso === undefined || iso === "") return null;
  const d = new Date(iso);
  return Number.isNaN(d.getTime()) ? null : d;
}

export function dateTime(iso) {
  const d = parse(iso);
  if (!d) return "—";
  return formatter({
    day: "numeric",
    month: "short",
    year: "numeric",
    hour: "2-digit",
    minute: "2-digit",
    hourCycle: "h23",
  }).format(d);
}

export function date(iso) {
  const d = parse(iso);
  return d ? formatter({ day: "numeric", month: "short", year: "numeric" }).format(d) : "—";
}

// The clinic's calendar day of an instant, "YYYY-MM-DD" (as the progress API's `date`).
export function dayOf(iso) {
  const d = parse(iso);
  if (!d) return "";
  const parts = Object.fromEntries(
    formatter({ year: "numeric", month: "2-digit", day: "2-digit" })
      .formatToParts(d)
      .map((p) => [p.type, p.value]),
  );
  return `${parts.year}-${parts.month}-${parts.day}`;
}

// A "YYYY-MM-DD" day as the clinic reads it ("2 Mar 2026"); the day is not an instant,
// so no time zone shifts it.
export function day(text) {
  const m = /^(\d{4})-(\d{2})-(\d{2})$/.exec(text || "");
  if (!m) return "—";
  const d = new Date(Date.UTC(Number(m[1]), Number(m[2]) - 1, Number(m[3]), 12));
  return new Intl.DateTimeFormat(locale(), {
    timeZone: "UTC",
    day: "numeric",
    month: "short",
    year: "numeric",
  }).format(d);
}

export function today() {
  return dayOf(new Date().toISOString());
}

export function timeEl(iso, withTime = true) {
  const el = document.createElement("time");
  if (iso) el.setAttribute("datetime", iso);
  el.textContent = withTime ? dateTime(iso) : date(iso);
  return el;
}
