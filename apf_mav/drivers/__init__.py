"""The drivers around the core: offline simulation, the live bridge, log replay, the local SITL loop."""
