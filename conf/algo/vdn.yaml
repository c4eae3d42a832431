# VD-RL = VDN: TorchRL VDNMixer + QMixerLoss.
name: vdn
