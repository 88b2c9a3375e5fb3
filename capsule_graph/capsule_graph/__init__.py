"""The suite's ROS graph, defined once: every node package imports its glue from here, and
this package imports none of them.

- `topics`: the topic table (name, type, QoS, counter field, publisher, required, unique);
- `qos`: the QoS profiles and the one adaptation to what publishers offer;
- `handshake`: the recorder handshake (producers start once the recorder is matched), the ack
  drain at the end, the second-publisher (CONFLICT) check;
- `ros_time`: seconds <-> ROS stamps;
- `log`: the suite's logging through rclpy (console format, /rosout, --log-level);
- `exits`: exit-code names.

`topics`, `ros_time` and `exits` import no rclpy, so pure packages may read them. The tree's
root (`repo_root`) is capsule_params', the pure base that the model may import too.
"""
