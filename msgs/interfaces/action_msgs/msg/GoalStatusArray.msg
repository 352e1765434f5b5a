# Published by an action server on `<action>/_action/status` whenever a goal changes state.
GoalStatus[] status_list
