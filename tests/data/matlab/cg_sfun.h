/* stand-in for Simulink generated-code trailer (tests only): nothing to add */
