//! End-to-end: simulate, write a trajectory, coarse-grain it.
