//! RGB <-> YUV conversion for the image formats (to be written).
