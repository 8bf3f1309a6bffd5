"""The simulated board as the outside sees it: link endpoints, pacing, fault injection and the
simulation-only side channels of the HIL bench."""
