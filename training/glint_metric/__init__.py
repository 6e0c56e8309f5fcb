"""glint's perceptual metric, training side (paper Sec. III-C, DESIGN Sec. 6).

Modules: ``io`` (the pinned model contract, ``training/metric_io.json``), ``data`` (reader of
``glint metric-data`` files), ``crop`` (crop preparation, bit-exact with the contract),
``model`` (siamese network, general perceptual metric), ``losses`` (WR-InfoNCE and the
baselines), ``train``, ``export`` (ONNX, int8, parity report), ``stats``.
"""
