"""The bundled default model (``default.safetensors``, lite arl-ndp) and its model card (``MODEL_CARD.md``)."""
