"""The ROS edge: CDR codec (cdr), message<->array conversion (messages), trial events
(protocol). Everything ROS-specific that is not a node lives here."""
