# A helper's answer to a confirmation. Sent to the requester on /<requester>/help/acks.

uint8 COMMITTED=1                 # accepted and adopted the updated plan
uint8 REFUSED=2                   # cannot do it any more (busy with another help, re-plan failed)
uint8 RELEASED=3                  # acknowledges a REJECT or CANCEL
uint8 COMPLETED=4                 # the help task has been carried out (re-sent until acknowledged)
uint8 FAILED=5                    # a committed helper gave up (reset, shutdown, simulator refused)

std_msgs/Header header
help_msgs/Auth auth               # signer, counter, time and signature (help_common/auth.py)
string request_id
string helper_id
string requester_id
uint8 result                      # COMMITTED, REFUSED, RELEASED or COMPLETED
uint32 sequence                   # sequence of the confirmation being answered
string reason
