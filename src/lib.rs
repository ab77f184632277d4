pub use nlst;
