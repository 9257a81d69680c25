"""legdrop_daq: acquisition for the legdrop drop bench.

The topic contract (:mod:`legdrop_daq.contract`) lives here, because this
package defines the data; legdrop_sim and legdrop_analysis import it.
"""
