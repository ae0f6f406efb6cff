# @package data
# Smoke-test size of the rotation sets.
val_size: 256
test_size: 2000
