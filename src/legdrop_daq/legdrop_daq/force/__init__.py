"""The Arduino force channel, without ROS.

:mod:`.protocol` is the serial frame protocol; :mod:`.calibration` the ADC
and the conversion to newtons; :mod:`.clock_mapping` device time to host
time; :mod:`.bridge` bytes to the contract's batches; :mod:`.serial_link`
the port read in a thread; :mod:`.arduino_standin` the firmware's frames on a
pseudo-terminal.
"""
