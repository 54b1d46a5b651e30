"""Runtime: the communication graph, the engines that run the hot loop, the simulation."""
