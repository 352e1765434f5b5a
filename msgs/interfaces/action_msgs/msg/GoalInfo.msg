# Identifies a goal of an action and when the server accepted it.
unique_identifier_msgs/UUID goal_id
builtin_interfaces/Time stamp
