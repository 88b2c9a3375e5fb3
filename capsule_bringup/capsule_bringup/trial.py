"""`./capsule trial`: the virtual trial of capsule_analysis.trial (ROS-free), plus what the
analyses may not import: `--bag`, one replayed run written as a rosbag2-compatible MCAP with the
simulator's own messages (capsule_sim.messages, serialized by rclpy, written by capsule_bag's
writer), so that `./capsule view BAG` and `./capsule analyze BAG` read it as a recorded run."""
from __future__ import annotations

from capsule_graph import topics as T
import math

from capsule_analysis import trial


class TrialBag:
    """One run as an MCAP (log time = model time): /capsule/state_batch and /capsule/events as the
    simulator publishes them, /controller/status every 20 ms of model time when the strategy has
    a status, and the segment as the simulator's parameters (record capsule_parameters: friction,
    substrate, every fold by its geometry), which the view draws."""

    STATUS_PERIOD = 0.02   # [s] of model time, as the controller node's status

    def __init__(self, path: str, runner, seg, strategy: str) -> None:
        import yaml

        from capsule_bag.writer import BagWriter

        self.runner = runner
        cp = runner.config.model.params
        params = {"fold": "none", "capsule.mu": cp.mu, "capsule.E": cp.E, "x_c0": seg.x_c0, "x_r0": seg.x_r0,
                  "folds": [f"x_b={f.x_b!r},h={f.h!r},w={f.w!r},E={f.E!r}" for f in seg.folds],
                  "trial.strategy": strategy, "trial.segment_seed": seg.seed, "trial.phase0": seg.phase0}
        text = yaml.safe_dump({"/capsule_sim": {"ros__parameters": params}}, sort_keys=False)
        self.w = BagWriter(path, run_metadata={"capsule_parameters": {"/capsule_sim": text}})
        for topic, typ in ((T.STATE_BATCH.name, "capsule_msgs/msg/CapsuleStateBatch"),
                           (T.EVENTS.name, "capsule_msgs/msg/HybridEventArray"),
                           (T.CONTROLLER_STATUS.name, "capsule_msgs/msg/ControllerStatus")):
            self.w.add_topic(topic, typ)
        self.seq = 0
        self.t_status = -math.inf

    def add(self, ch, ctrl) -> None:
        from rclpy.serialization import serialize_message

        from capsule_sim.messages import batch_msg, events_msg

        ns = int(round(ch.t0 * 1e9))
        self.w.write(T.STATE_BATCH.name, ns, serialize_message(batch_msg(ch, self.runner.dt)))
        self.w.write(T.EVENTS.name, ns, serialize_message(events_msg(ch)))
        if ctrl is not None and hasattr(ctrl, "status") and ch.t1 - self.t_status >= self.STATUS_PERIOD - 1e-9:
            self.w.write(T.CONTROLLER_STATUS.name, int(round(ch.t1 * 1e9)), serialize_message(self._status(ctrl, ch.t1)))
            self.seq += 1
            self.t_status = ch.t1
        self.w.tick()

    def _status(self, ctrl, t: float):
        from capsule_graph.ros_time import to_time
        from capsule_msgs.msg import ControllerStatus

        st = ctrl.status()
        m = ControllerStatus()
        m.header.stamp = to_time(t)
        m.seq = self.seq
        m.phase, m.phase_label, m.x_c, m.v_avg = int(st.phase), st.phase_label, st.x_c, st.v_avg
        m.fold_position, m.folds_crossed = st.fold_position, st.folds_crossed
        m.commanded_amplitude, m.commanded_frequency = st.commanded_amplitude, st.commanded_frequency
        m.time_in_phase, m.boost_time_used, m.message = st.time_in_phase, st.boost_time_used, st.message
        m.crossing_probability, m.crossing_probability_lower = st.crossing_probability, st.crossing_probability_lower
        return m

    def close(self) -> None:
        self.w.close()


def main(argv: list[str]) -> int:
    return trial.main(argv, bag_writer=TrialBag)
