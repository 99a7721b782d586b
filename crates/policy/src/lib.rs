//! The Proximity-Aware policy in candle: visual backbones, GRU beliefs, state attention, Gaussian action head and auxiliary heads
