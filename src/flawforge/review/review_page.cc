// The review page: one file, no outside resources (the server's token rides
// on every request it makes).
#include <string>

#include "flawforge/review/review_server.h"

namespace flawforge::review {

const std::string& ReviewPage() {
  static const std::string page = R"HTML(<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>flawforge review</title>
<style>
body{font:14px system-ui,sans-serif;margin:0;background:#1d1f21;color:#ddd}
header{position:sticky;top:0;background:#2a2d30;padding:8px 12px;display:flex;gap:14px;align-items:center;flex-wrap:wrap;z-index:2}
header h1{font-size:16px;margin:0}
#progress{font-weight:600}
#bar{width:160px;height:8px;background:#444;border-radius:4px;overflow:hidden}
#bar div{height:100%;background:#4caf50}
select,input{background:#111;color:#ddd;border:1px solid #555;padding:2px 4px}
#grid{display:grid;grid-template-columns:repeat(auto-fill,minmax(220px,1fr));gap:10px;padding:12px}
.tile{background:#2a2d30;border:2px solid #2a2d30;border-radius:6px;padding:6px}
.tile.sel{border-color:#64b5f6}
.tile.accept{background:#1f3a24}.tile.reject{background:#4a2020}
.tile img{width:100%;image-rendering:pixelated;cursor:zoom-in;display:block;background:#000}
.meta{display:flex;justify-content:space-between;margin:4px 0;font-size:12px}
.buttons{display:flex;gap:6px}
.buttons button{flex:1;padding:4px;border:0;border-radius:4px;cursor:pointer;color:#fff}
button.accept{background:#2e7d32}button.reject{background:#c62828}
.status{font-size:12px;text-transform:uppercase}
#zoom{position:fixed;inset:0;background:rgba(0,0,0,.9);display:none;align-items:center;justify-content:center;flex-direction:column;z-index:3}
#zoom img{max-width:96vw;max-height:88vh;image-rendering:pixelated}
#help{font-size:12px;color:#aaa}
</style></head><body>
<header><h1>flawforge review: <span id="dataset"></span></h1>
<span id="progress">loading</span><div id="bar"><div style="width:0"></div></div>
<label>type <select id="ftype"><option value="">all</option></select></label>
<label>score &ge; <input id="fscore" type="number" step="0.05" min="0" max="1" value="0" style="width:60px"></label>
<label>show <select id="fstatus"><option value="todo">not reviewed</option><option value="">all</option>
<option value="accept">accepted</option><option value="reject">rejected</option></select></label>
<label><input id="fdefects" type="checkbox" checked> defects only</label>
<span id="help">keys: &larr; &rarr; move &middot; a accept &middot; r reject &middot; u undo &middot; z zoom &middot; o outlines</span>
</header>
<div id="grid"></div>
<div id="zoom"><img id="zimg" alt=""><div id="zinfo"></div></div>
<script>
"use strict";
const token = new URLSearchParams(location.search).get("token") || "";
const q = (p, extra) => p + "?token=" + encodeURIComponent(token) + (extra || "");
let samples = [], shown = [], sel = 0, outline = true, zoomed = false;
const $ = id => document.getElementById(id);
function setProgress(p) {
  $("progress").textContent = p.reviewed + " of " + p.total + " reviewed (" + p.accepted +
      " accepted, " + p.rejected + " rejected)";
  $("bar").firstElementChild.style.width = (p.total ? 100 * p.reviewed / p.total : 0) + "%";
}
function visible(s) {
  const t = $("ftype").value, st = $("fstatus").value, min = parseFloat($("fscore").value) || 0;
  if ($("fdefects").checked && !s.types.length) return false;
  if (t && !s.types.includes(t)) return false;
  if (st === "todo" ? s.decision !== "" : st && s.decision !== st) return false;
  if (min > 0 && (s.score === null || s.score < min)) return false;
  return true;
}
function tile(s, i) {
  const d = document.createElement("div");
  d.className = "tile" + (s.decision ? " " + s.decision : "") + (i === sel ? " sel" : "");
  d.dataset.index = s.index;
  const img = document.createElement("img");
  img.loading = "lazy";
  img.alt = "sample " + s.index;
  img.src = q("/image/" + s.index, "&size=256&outline=" + (outline ? 1 : 0));
  img.onclick = () => { sel = i; zoom(true); };
  const meta = document.createElement("div");
  meta.className = "meta";
  meta.innerHTML = "<span>#" + s.index + " " + (s.types.join(", ") || "OK") + "</span><span>" +
      (s.score === null ? "" : "score " + s.score.toFixed(2)) + "</span>";
  const status = document.createElement("div");
  status.className = "status";
  status.textContent = s.decision ? s.decision + "ed" : "not reviewed";
  const b = document.createElement("div");
  b.className = "buttons";
  for (const what of ["accept", "reject"]) {
    const btn = document.createElement("button");
    btn.className = what;
    btn.textContent = what;
    btn.onclick = () => { sel = i; decide(what); };
    b.appendChild(btn);
  }
  d.append(img, meta, status, b);
  return d;
}
function render() {
  shown = samples.filter(visible);
  sel = Math.min(sel, Math.max(0, shown.length - 1));
  const g = $("grid");
  g.replaceChildren(...shown.map(tile));
  if (zoomed) zoom(true);
}
async function decide(what) {
  const s = shown[sel];
  if (!s) return;
  const r = await fetch(q("/api/review"), {method: "POST", headers: {"Content-Type": "application/json"},
                                             body: JSON.stringify({index: s.index, decision: what})});
  if (!r.ok) { alert("not saved: " + await r.text()); return; }
  const j = await r.json();
  s.decision = j.decision;
  setProgress(j.progress);
  const keepPlace = shown[sel + 1] ? shown[sel + 1].index : null;
  render();
  const at = shown.findIndex(x => x.index === keepPlace);
  if ($("fstatus").value === "" && sel + 1 < shown.length) sel++;
  else if (at >= 0 && $("fstatus").value !== "") sel = at;
  select(sel);
}
function select(i) {
  if (!shown.length) return;
  sel = Math.max(0, Math.min(i, shown.length - 1));
  document.querySelectorAll(".tile.sel").forEach(t => t.classList.remove("sel"));
  const t = $("grid").children[sel];
  if (t) { t.classList.add("sel"); t.scrollIntoView({block: "nearest"}); }
  if (zoomed) zoom(true);
}
function zoom(on) {
  zoomed = on && shown.length > 0;
  $("zoom").style.display = zoomed ? "flex" : "none";
  if (!zoomed) return;
  const s = shown[sel];
  $("zimg").src = q("/image/" + s.index, "&outline=" + (outline ? 1 : 0));
  $("zinfo").textContent = "#" + s.index + " " + (s.types.join(", ") || "OK") + " from " + s.source +
      (s.score === null ? "" : ", critic score " + s.score.toFixed(3)) + (s.decision ? ", " + s.decision + "ed" : "");
}
$("zoom").onclick = () => zoom(false);
document.addEventListener("keydown", e => {
  if (e.target.tagName === "INPUT" || e.target.tagName === "SELECT") return;
  const k = e.key;
  if (k === "a") decide("accept");
  else if (k === "r") decide("reject");
  else if (k === "u") decide("");
  else if (k === "ArrowRight" || k === "j") select(sel + 1);
  else if (k === "ArrowLeft" || k === "k") select(sel - 1);
  else if (k === "z" || k === "Enter") zoom(!zoomed);
  else if (k === "Escape") zoom(false);
  else if (k === "o") { outline = !outline; render(); }
  else return;
  e.preventDefault();
});
for (const id of ["ftype", "fscore", "fstatus", "fdefects"]) $(id).onchange = () => { sel = 0; render(); };
fetch(q("/api/samples")).then(r => r.json()).then(j => {
  samples = j.samples;
  $("dataset").textContent = j.dataset;
  const types = [...new Set(samples.flatMap(s => s.types))].sort();
  for (const t of types) $("ftype").add(new Option(t, t));
  setProgress(j.progress);
  render();
  document.body.dataset.ready = "1";
});
</script></body></html>
)HTML";
  return page;
}

}  // namespace flawforge::review
