"""The AS5311 hip-height encoder, without ROS.

:mod:`.as5311` holds the chip's facts (decoding, frame formats, pole-pair
unwrap); :mod:`.emulator` an emulated chip; :mod:`.backends` the ways to read
it (spidev, GPIO, emulated); :mod:`.sampler` the 8 kHz sampling process and
its ring; :mod:`.stream` the reads turned into the contract's batches.
"""
