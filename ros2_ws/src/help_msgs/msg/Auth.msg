# Proof of origin of a fleet message (help_common/auth.py). A receiver in auth mode "enforce"
# drops a message whose signer, signature, counter or timestamp does not check out.
# The signature covers the canonical bytes: a domain tag, the message type, the topic and the
# CDR serialisation of the whole message with this block's signature left empty.

string signer_id                  # key id in the fleet registry: a robot id, "warehouse_sim",
                                  # "<robot>.detector" or "operator"; "" = unsigned
uint32 key_version                # which of the signer's registered keys signed (key rotation)
uint64 epoch                      # random per signing process: counters are fresh per (signer, epoch),
                                  # so two processes sharing one key id never lock each other out
uint64 counter                    # strictly increasing per signer and epoch (starts at the wall clock in ns)
int64 stamp_ns                    # wall-clock time of signing, ns since the Unix epoch
uint8[] signature                 # Ed25519 signature (64 bytes); empty = unsigned
