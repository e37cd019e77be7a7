"""The shooter: runs rollouts and arbitrates control between the task policy and the skills."""
