"""Pure numerics of occrisk: numpy, scipy and (in ``fcl_adapter`` only) python-fcl."""
