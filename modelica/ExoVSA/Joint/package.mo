within ExoVSA;
package Joint "The VSA-MC joint with a magnetic coupler (seed 001)"
end Joint;
