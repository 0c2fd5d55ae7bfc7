KPL/FK
SC_CAMERA: a CK frame of the example spacecraft -999 (OpenCV camera axes: +z boresight).
\begindata
FRAME_SC_CAMERA          = -999100
FRAME_-999100_NAME       = 'SC_CAMERA'
FRAME_-999100_CLASS      = 3
FRAME_-999100_CLASS_ID   = -999100
FRAME_-999100_CENTER     = -999
CK_-999100_SCLK          = -999
CK_-999100_SPK           = -999
\begintext
