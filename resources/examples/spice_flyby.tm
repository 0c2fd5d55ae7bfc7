KPL/MK
Meta-kernel of resources/examples/spice_flyby.sispo (paths relative to this file).
\begindata
KERNELS_TO_LOAD = ( 'spice_flyby.bsp' 'spice_flyby.tsc' 'spice_flyby.tf' 'spice_flyby.bc' )
\begintext
