pub mod compleib;
