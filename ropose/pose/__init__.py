"""The RoPose keypoint network: model, targets, crops, data, decoding, training."""
