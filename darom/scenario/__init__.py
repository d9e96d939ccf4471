"""The SUMO side of the on-ramp scenario, free of Gymnasium and of any learner.

* :mod:`darom.scenario.network`: the road (plain XML + netconvert -> ``onramp.net.xml``);
* :mod:`darom.scenario.demand`: mainline demand, driver profiles, the route file;
* :mod:`darom.scenario.ngsim`: the NGSIM derivation of demand and desired speeds;
* :mod:`darom.scenario.observation`: s_t from vehicle arrays (pure functions);
* :mod:`darom.scenario.reward`: R_t from step quantities (pure functions);
* :mod:`darom.scenario.config`: the environment's configuration dict.

:class:`darom.scenario.env.OnRampMergeEnv` puts them together.
"""
