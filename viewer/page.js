// handmodel viewer: keyboard shortcuts (space: play/pause, h: panel, b: bones or capsules)
// and the time readout.
(function () {
  "use strict";
  document.addEventListener("keydown", function (event) {
    if (event.target && /^(INPUT|TEXTAREA|SELECT)$/.test(event.target.tagName)) {
      return;
    }
    var overlay = document.getElementById("hm-overlay");
    if (event.key === "h" && overlay) {
      overlay.classList.toggle("hm-hidden");
    } else if (event.key === "b" && typeof viewer !== "undefined") {
      var bones = viewer.scene_tree.find(["meshcat", "handmodel", "hand"]).object;
      var showBones = !bones.visible;
      viewer.set_property(["meshcat", "handmodel", "hand"], "visible", showBones);
      viewer.set_property(["meshcat", "handmodel", "capsules"], "visible", !showBones);
      if (viewer.set_dirty) {
        viewer.set_dirty();  // a paused animation draws only when told
      }
    } else if (event.key === " " && typeof viewer !== "undefined" && viewer.animator) {
      event.preventDefault();
      if (viewer.animator.playing) {
        viewer.animator.pause();
      } else {
        viewer.animator.play();
      }
    }
  });
  // the animation's clock runs in seconds of the recording (fps = drawn frames per second)
  var readout = document.getElementById("hm-time");
  if (!readout) {
    return;
  }
  var rate = parseFloat(readout.dataset.rate);
  var step = parseInt(readout.dataset.step, 10);
  var recorded = parseInt(readout.dataset.recorded, 10);
  var shown = null;
  function tick() {
    var anim = typeof viewer !== "undefined" ? viewer.animator : null;
    var t = 0;
    if (anim && anim.actions && anim.actions.length > 0) {
      var duration = anim.actions[0].getClip().duration;
      t = anim.actions[0].time;
      if (duration > 0) {
        t = Math.min(Math.max(t, 0), duration);
      }
    }
    var drawn = Math.round(t * rate);
    var frame = Math.min(drawn * step, recorded - 1) + 1;
    var text = "t = " + (drawn / rate).toFixed(2) + " s \u00b7 frame " + frame + " of " + recorded;
    if (text !== shown) {
      readout.textContent = text;
      shown = text;
    }
    window.requestAnimationFrame(tick);
  }
  window.requestAnimationFrame(tick);
})();
