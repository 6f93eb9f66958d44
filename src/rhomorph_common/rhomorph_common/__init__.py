"""rclpy helpers shared by every RhoMorph package (no RhoMorph messages, no RhoMorph logic).

- threads: CommandThread (a static wait set for a fixed set of subscriptions), SpinThread
  (an executor in a background thread, stopped safely), PeriodicThread (periodic work that
  keeps the executor asleep)
- background: BackgroundNode (a node in its own context, spun in a thread)
- qos: the QoS profiles of the workspace's topics
- params: ParamSpec tables declared with description and range
"""
