"""Screenshot of ``coopcarry play``'s viewer with its overlay, on an X display (Xvfb headless).

The session's force comes from a script (a 6 N pull for a second from 0.5 s) instead of the
mouse, and the screen is grabbed mid-push.  Needs an X server and Pillow with XCB, e.g.::

    Xvfb :99 -screen 0 1500x960x24 &
    DISPLAY=:99 python scripts/play_screenshot.py docs/figures/play.png
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path


def main(out: str) -> int:
    import mujoco
    import mujoco.viewer
    from PIL import ImageGrab

    from coopcarry.api import load_scenario
    from coopcarry.play import PlaySession, ScriptedForce

    with tempfile.TemporaryDirectory() as tmp:
        session = PlaySession(load_scenario("exp2_proposed"),
                              Path(tmp) / "run")  # fmt: skip
        scene = session.parts.scene
        viewer = mujoco.viewer.launch_passive(scene.model, scene.data, key_callback=session.key,
                                              show_left_ui=False, show_right_ui=False)  # fmt: skip
        session.aim(viewer)
        grabbed = {}

        def sync(s: PlaySession) -> bool:
            s.show(viewer)
            viewer.sync()
            if s.sim.tick * s.parts.info.control_period_s > 1.2 and not grabbed:
                time.sleep(0.5)  # let the viewer draw the frame
                vp = viewer.viewport
                grabbed["image"] = ImageGrab.grab().crop((0, 0, vp.width, vp.height))
            return viewer.is_running() and "image" not in grabbed

        push = ScriptedForce(lambda t: 6.0 if 0.5 <= t < 1.5 else 0.0)
        session.run(push, realtime=True, after_frame=sync)
        viewer.close()
    grabbed["image"].save(out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1] if len(sys.argv) > 1 else "play.png"))
