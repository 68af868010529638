# The requester's decision on one offer. Sent to the helper on /<helper>/help/confirmations.
# An ACCEPT is re-sent until the helper acknowledges it.

uint8 ACCEPT=1
uint8 REJECT=2
uint8 CANCEL=3                    # the requester withdraws an earlier ACCEPT
uint8 CLOSE=4                     # the requester acknowledges COMPLETED or FAILED: the exchange is over

std_msgs/Header header
help_msgs/Auth auth               # signer, counter, time and signature (help_common/auth.py)
string request_id
string requester_id
string helper_id
uint8 decision                    # ACCEPT, REJECT, CANCEL or CLOSE
string strategy                   # selection strategy that decided: optimal, closest, first
uint32 sequence                   # 0 on first send, +1 on every re-send
string reason                     # NL reason, e.g. "least tau_help + tau_new (7)"
