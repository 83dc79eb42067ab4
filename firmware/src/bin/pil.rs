//! Processor in the loop for the plant the build's deployment config names
//! ([`firmware::Plant`]): [`firmware::pil::run`].
#![no_std]
#![no_main]

firmware::processor_in_the_loop!(firmware::Plant);
