// fowm's one script: the episode page's time slider. Moving it shows each camera's frame at
// that control step and moves the cursor of every plot to the same step. Everything else on
// the site works without JavaScript.
"use strict";
document.querySelectorAll("[data-timeline]").forEach((root) => {
  const slider = root.querySelector("input#step");
  if (!slider) return;
  const label = root.querySelector("#step-label");
  const frames = root.querySelectorAll("img[data-frame-base]");
  const charts = root.querySelectorAll(".chart[data-x0]");
  const show = () => {
    const k = Number(slider.value);
    if (label) label.textContent = String(k);
    frames.forEach((img) => { img.src = img.dataset.frameBase + k; });
    charts.forEach((c) => {
      const x0 = Number(c.dataset.x0), x1 = Number(c.dataset.x1);
      const p0 = Number(c.dataset.p0), p1 = Number(c.dataset.p1);
      const px = x1 === x0 ? p0 : p0 + ((k - x0) / (x1 - x0)) * (p1 - p0);
      const line = c.querySelector("line.cursor");
      if (line) { line.setAttribute("x1", px); line.setAttribute("x2", px); }
      c.dataset.cursor = String(k);
    });
  };
  slider.addEventListener("input", show);
  show();
});
