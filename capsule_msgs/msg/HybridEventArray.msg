# The hybrid events located over one stretch of model time (may be empty).
std_msgs/Header header    # stamp: model time at the end of the stretch
uint64 batch_seq          # consecutive per run, like CapsuleStateBatch.batch_seq
HybridEvent[] events
