"""The ROS layer: our message types on top of ROS 2 Humble's (:mod:`.typestore`), the episode's
streams as ROS 2 messages (:mod:`.messages`), many messages serialised or deserialised at once
(:mod:`.bulk_encode`, :mod:`.bulk_decode`) and ROS bags as inputs (:mod:`.bags`)."""
