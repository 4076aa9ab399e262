within ExoVSA;
package Human "The user's arm (thesis section 3.3) with the cuff to the exoskeleton"
end Human;
