"""The paper's algorithms: MAML-TRPO, MAML SPSA-Delta and MAML SPSA-Track on Meta-World ML1."""
