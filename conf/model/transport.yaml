# Samples of the last `memory` steps carried to the present by the forecast current, each with
# its noise grown by what the forecast error makes of its position (stmcts/models/transport.py).
_target_: stmcts.models.transport.TransportModel
memory: 30  # [steps]
# independent: each sample's displacement error as its own noise (the age noise); correlated: the
# expected kernel with the errors that samples carried by the same forecast share
displacement: independent
