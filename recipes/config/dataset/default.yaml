# The offline dataset (D4RL-format HDF5). Shared by train_world_model and the MAPLE recipe.
path: null              # a local D4RL-format .hdf5 file; if it does not exist and generate_env is set, it is collected there
env_id: null            # the env of the data (null: the file's metadata); picks the termination rule
generate_env: null      # e.g. HalfCheetah-v5: collect uniform-random data into `path` when it is missing
generate_size: 50000    # transitions to collect
generate_seed: 0
