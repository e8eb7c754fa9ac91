"""MT-PS-CNN: training on rig-sim data, export to ONNX, evaluation.

# Layout
- `net`: the network (`Config`, `MTPSCNN`, `count_parameters`).
- `preprocess`: the contract's preprocessing `rms-v1` and canonical order `azimuth-v1`.
- `export`: ONNX export (contracts `mtpscnn-onnx/2` and /1, opset 17, dynamic B, Q, H, W) and the model card.
- `data`: rig-sim dataset shards (`rig-sim-dataset/1`), sampling and augmentation; the Lambertian check set.
- `train`: the training loop and its profiles (`python3 -m mtpscnn.train`).
- `png`, `diligent`: reading DiLiGenT folders (16-bit PNG) with numpy alone.
- `evaluate`: DiLiGenT evaluation through ONNX Runtime beside least squares.
"""
