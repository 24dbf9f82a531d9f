"""Plant-neutral layer: the types every plant shares, the Plant protocol and its conformance check.

It sits below sim/ and app/ and imports only numpy: `plant.types` (GaitCycle, ImpedanceParams,
ParamBounds, PlantDescription, errors), `plant.protocol` (the Plant interface) and
`plant.conformance` (check_plant, run against every implementation).
"""
