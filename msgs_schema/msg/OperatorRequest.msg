# An operator's request to a running loop node (`blade rearm`), authenticated with the run's
# key like every loop message. header.stamp: the operator's wall clock when it was sent (a node
# acts only on a request stamped within its freshness window).
std_msgs/Header header
# Sequence number of the request (the sender's wall clock in us): a node acts on a request only
# if its k is above every k it acted on before (a replayed request is refused).
uint64 k
# What is asked. "rearm": re-arm a tripped stability monitor (the loop closes again).
string request
# The name of the node the request is for (e.g. "lqr"); other nodes ignore it.
string node
# SHA-256 digest of the design the operator means: a node of another design refuses it.
string design
# Authentication tag: HMAC-SHA256 (hex) under the run's key of the topic name and every byte
# of this message before this field (blade_node_base.auth).
string auth
