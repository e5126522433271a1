"""The Foxglove layout of a fleet: the scene, the plots and the log together (docs/foxglove-layout.json).

Built with the Foxglove SDK's layout types (`foxglove.layouts`), for the topics of
`sim.fleet.scene`; the 3D panel looks straight down on the world frame (2D).  The shipped
file is the paper's fleet:

    python -m sim.fleet.layout scenarios/paper.toml > docs/foxglove-layout.json
"""

from __future__ import annotations

import json
import sys
from typing import Sequence

from sim.fleet.scene import FRAME, LOG_TOPIC, SCENE_TOPIC, plot_topic

PALETTE_HEX = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
               "#17becf")


def foxglove_layout(robots: Sequence[str], *, centre: tuple[float, float] = (0.0, 0.0), extent_m: float = 50.0) -> str:
    import foxglove.layouts as fl

    def series(field: str, *, dashed: bool = False) -> list:
        return [fl.PlotSeries(value=f"{plot_topic(r)}.{field}", label=f"{field} {r}",
                              color=PALETTE_HEX[i % len(PALETTE_HEX)], line_style="dashed" if dashed else "solid")
                for i, r in enumerate(robots)]

    def plot(title: str, paths: list, y_label: str):
        return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=paths, y_axis_label=y_label, show_legend=True,
                                                              legend_display="top", time_window_mode="automatic"))

    scene = fl.ThreeDeePanel(title="fleet", config=fl.ThreeDeeConfig(
        follow_tf=FRAME, follow_mode="follow-none",
        camera_state=fl.ThreeDeeCameraState(perspective=False, distance=extent_m, phi=0.0, theta_offset=0.0,
                                            target=(centre[0], centre[1], 0.0)),
        topics={SCENE_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True)}))
    plots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=1, content=plot("gamma - mean gamma", series("gamma_minus_mean"), "gamma (s / lambda)")),
        fl.SplitItem(proportion=1, content=plot("v (solid), vd (dashed)", series("v") + series("vd", dashed=True),
                                                "m/s")),
        fl.SplitItem(proportion=1, content=plot("path errors y1", series("y1"), "m")),
    ])
    log = fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render=LOG_TOPIC, show_name=True))
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=3, content=scene), fl.SplitItem(proportion=1, content=log)])),
        fl.SplitItem(proportion=2, content=plots),
    ]))
    return json.dumps(json.loads(layout.to_json()), indent=2, sort_keys=True) + "\n"


def main(argv: list[str]) -> int:
    from sim.scenario import load_scenario

    sc = load_scenario(argv[0])
    centres = [getattr(r.path, "cx", 0.0) for r in sc.robots], [getattr(r.path, "cy", 0.0) for r in sc.robots]
    centre = (sum(centres[0]) / len(centres[0]), sum(centres[1]) / len(centres[1]))
    sys.stdout.write(foxglove_layout(sc.robot_ids, centre=centre))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
