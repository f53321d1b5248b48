"""Field models: what the robot believes about the field, built from its samples.

Each model is one module here plus one YAML in ``conf/model/`` (``model=window|transport|
spacetime``), implementing :class:`stmcts.models.protocol.FieldModel`.
"""
