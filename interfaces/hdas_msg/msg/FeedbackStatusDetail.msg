# One joint's error: error_code as in the driver document (0/1 disabled, 2 motor disconnected, ...).
string name
uint32 error_code
string[] error_description
