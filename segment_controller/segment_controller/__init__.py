"""segment_controller."""

# the rclpy executors a node process can spin (--executor): "waitset" segment_controller.executor's
# own (the default: timers first, so a real-time tick never waits behind a burst of messages; see the
# README's "Speed"); "events" rclpy.experimental.EventsExecutor; "single" rclpy.executors.SingleThreadedExecutor
EXECUTORS = ("waitset", "events", "single")
DEFAULT_EXECUTOR = "waitset"
