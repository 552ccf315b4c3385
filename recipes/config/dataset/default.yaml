# The offline dataset (D4RL-format HDF5). Shared by train_world_model and the MAPLE recipe.
path: null              # a local D4RL-format .hdf5 file (null with generate_env: generated into the run dir)
env_id: null            # the env of the data (null: the file's metadata); picks the termination rule
generate: false         # true: collect uniform-random data into `path` (which must not exist yet)
generate_env: null      # e.g. HalfCheetah-v5: the env to collect in (needed by generate, or with path null)
generate_size: 50000    # transitions to collect
generate_seed: 0
