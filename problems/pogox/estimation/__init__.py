"""State estimation of PogoX: the MHE (``model``, ``mhe``) and simple estimators (``simple``)."""
