# What an episode is: the first message of its file, at the episode's start (its first sample, or its
# first phase's start when that is earlier).
std_msgs/Header header
string episode_id
string source
string object
# "stable", "unstable" or "" when unknown
string label
# shape prototype, -1 when none
int32 prototype
# the trial.json fields as given plus derived values, as JSON
string meta_json
