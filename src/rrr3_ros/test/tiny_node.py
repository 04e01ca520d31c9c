"""A minimal rrr3 node for the run_node/NodeProcess tests: ticks, exits, fails on request.

Parameters: ``period`` (s, > 0) of a timer that publishes a counter on ``tick``;
``exit_after`` ticks (0 = never) then ``request_exit(exit_code)``; ``fail_after`` ticks
(0 = never) then raise from the timer callback; ``marker`` (path, optional) written by
``on_shutdown`` so a test can see the hook ran.
"""

from __future__ import annotations

import sys
from pathlib import Path

from rrr3_ros.node_main import RunnableNode, run_node
from rrr3_ros.qos import data_qos
from std_msgs.msg import UInt64


class TinyNode(RunnableNode):
    def __init__(self) -> None:
        super().__init__("tiny")
        period = float(self.declare_parameter("period", 0.01).value)
        if period <= 0.0:
            raise ValueError(f"parameter 'period' must be > 0 s, got {period}")
        self._exit_after = int(self.declare_parameter("exit_after", 0).value)
        self._exit_code = int(self.declare_parameter("exit_code", 0).value)
        self._fail_after = int(self.declare_parameter("fail_after", 0).value)
        self._marker = str(self.declare_parameter("marker", "").value)
        self._pub = self.create_publisher(UInt64, "tick", data_qos())
        self._ticks = 0
        self.create_timer(period, self._tick)

    def _tick(self) -> None:
        self._ticks += 1
        self._pub.publish(UInt64(data=self._ticks))
        if self._fail_after and self._ticks >= self._fail_after:
            raise RuntimeError(f"tiny node failing on purpose at tick {self._ticks}")
        if self._exit_after and self._ticks >= self._exit_after:
            self.request_exit(self._exit_code)

    def on_shutdown(self) -> None:
        if self._marker:
            Path(self._marker).write_text(f"ticks={self._ticks}\n")


if __name__ == "__main__":
    # The executor comes first on the command line: tiny_node.py --executor events|single --ros-args ...
    kind = "events"
    if sys.argv[1:2] == ["--executor"]:
        kind = sys.argv[2]
        del sys.argv[1:3]
    sys.exit(run_node(TinyNode, executor=kind))
