"""What the page itself draws: frames per second counted in the browser, and the GPU it draws with.

The console's own rates ("scene updates sent N Hz", :func:`console.words.diagnostics`) count
what the server sends; whether the tab shows it is the browser's business. viser renders on
demand (a frame when the scene changed, else a 1 s heartbeat), so the page's drawn frames per
second are: the scene updates it could keep up with, fewer on a slow machine or with software
WebGL, ~1 at rest. This module sends each tab a small script (viser's RunJavascript message)
that counts the frames the page draws into its screen -- each clear of the colour buffer of a
WebGL context's default framebuffer starts one (three.js clears once per frame, render targets
are not the screen) -- and writes the count of the last second into the status panel's
``<span id="flexteleop-drawn">`` (:data:`DRAWN_HTML`), with "software WebGL" where the browser
renders without a GPU. viser's own notice about software WebGL stays open until closed by hand
and hides the panel's top; the script folds it into that line after :data:`NOTICE_S` seconds.
"""

from __future__ import annotations

from viser import _messages

SPAN_ID = "flexteleop-drawn"
NOTICE_S = 6.0  # [s] how long viser's software-WebGL notice stays before it folds into the line
DRAWN_HTML = f'<span id="{SPAN_ID}" style="color:#666;font-size:12px">page: counting frames drawn ...</span>'

_SCRIPT = """
(() => {
  if (window.__flexteleopDrawn) return;
  const st = (window.__flexteleopDrawn = { frames: 0, software: false, folded: false });
  const SOFT = /swiftshader|llvmpipe|softpipe|software/i;
  try {
    const gl = document.createElement("canvas").getContext("webgl2");
    const info = gl && gl.getExtension("WEBGL_debug_renderer_info");
    st.software = !!info && SOFT.test(String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL)));
  } catch (e) {}
  for (const C of [window.WebGL2RenderingContext, window.WebGLRenderingContext]) {
    if (!C) continue;
    const clear = C.prototype.clear;
    C.prototype.clear = function (mask) {
      if (mask & this.COLOR_BUFFER_BIT && this.getParameter(this.FRAMEBUFFER_BINDING) === null) st.frames++;
      return clear.call(this, mask);
    };
  }
  setInterval(() => {
    const n = st.frames;
    st.frames = 0;
    const el = document.getElementById("__SPAN__");
    if (el) el.textContent = "page: frames drawn " + n + "/s" + (st.software ? " (software WebGL, no GPU)" : "");
  }, 1000);
  setTimeout(() => {
    for (const t of document.querySelectorAll(".mantine-Notification-title")) {
      if (!/software webgl/i.test(t.textContent || "")) continue;
      const box = t.closest(".mantine-Notification-root");
      const close = box && box.querySelector("button");
      if (close) {
        close.click();
        st.folded = true;
      }
    }
  }, __NOTICE_MS__);
})();
""".replace("__SPAN__", SPAN_ID).replace("__NOTICE_MS__", str(int(NOTICE_S * 1000)))


def install(client) -> None:
    """Send one tab (a viser ``ClientHandle``) the frame counter (module doc). viser has no public
    call for this; its own plotly support sends the same message this way."""
    client._websock_connection.queue_message(_messages.RunJavascriptMessage(source=_SCRIPT))
