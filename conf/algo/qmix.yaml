# QMIX: TorchRL QMixer (state = concatenated observations) + QMixerLoss.
name: qmix
mixing_embed_dim: 32
