"""glint's learned instance segmenter, training side (issue #17, DESIGN Sec. 2 segment/).

Class-agnostic instance masks from one RGB-D frame, trained from scratch on ``glint synth``
totes of the library parts (no human labels, no pretrained weights) and run on the device
through the same ONNX path as the metric. Modules: ``io`` (the pinned contract
``training/segment_io.json``: frame preparation and centre-offset decoding, bit-exact with
``src/segment/``), ``data`` (BOP datasets -> prepared inputs and training targets, domain
randomization), ``model`` (the network), ``train``, ``evaluate`` (mask AP / mean best IoU),
``export`` (ONNX, int8, parity report, the Rust parity test's reference).
"""
